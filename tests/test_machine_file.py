"""The machine file: its ``[machine]`` and ``[[axes]]`` tables, the registry of machine types,
and the checks that need no simulation (each bad value is named)."""

from __future__ import annotations

from pathlib import Path

import pytest

from cosim.cli import main
from cosim.errors import ScenarioError
from cosim.machines import load_machine, machine_type, machine_types
from cosim.scenario import load_scenario

AXIS = """
[[axes]]
name = "{name}"
node_id = {node}
feed_constant_m = 0.01
[axes.ports]
torque_in = "T"
theta_m = "phi"
omega_m = "w"
x_load = "s"
v_load = "v"
"""


def write(tmp_path: Path, body: str, axes: str | None = None) -> Path:
    path = tmp_path / "m.toml"
    head = '[machine]\nname = "m"\nfmu = "plant.fmu"\nfirmware_path = "python"\n'
    path.write_text(head + (AXIS.format(name="x", node=1) if axes is None else axes) + body)
    (tmp_path / "plant.fmu").write_bytes(b"PK")  # exists: load_scenario checks the path only
    return path


def test_shipped_machines_are_data() -> None:
    """Each shipped machine file names its type, its plant and its drives with their ports."""
    for name, drives in (("ballscrew", [1]), ("rackpinion", [1, 2]), ("pressbrake", [1, 2])):
        sc = load_scenario(name)
        assert sc.machine.type == name
        assert [ax.node_id for ax in sc.axes] == drives
        assert all(ax.ports.x_load and ax.firmware_prefix for ax in sc.axes)
    assert set(machine_types()) >= {"torque_axes", "ballscrew", "rackpinion", "pressbrake"}
    assert load_scenario("pressbrake").machine.drive_type == "hydraulic"


def test_a_partial_section_keeps_the_defaults_of_that_section(tmp_path: Path) -> None:
    """``[experiments.velocity_loop]`` with one key keeps the velocity loop's own defaults
    (a 0.002 m/s chirp), not those of the class it shares with the mechanics (0.2 N m)."""
    sc = load_scenario(str(write(tmp_path, "[experiments.velocity_loop]\nrepeats = 1\n")))
    assert sc.experiments.velocity_loop.repeats == 1
    assert sc.experiments.velocity_loop.amplitude == 0.002
    assert sc.experiments.mechanics.amplitude == 0.2
    sc = load_scenario("ballscrew", ["experiments.velocity_loop.duration_s=1"])
    assert sc.experiments.velocity_loop.amplitude == 0.002


def test_fmu_path_is_taken_from_the_file_folder(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    path = write(tmp_path, "")
    monkeypatch.chdir(tmp_path.parent)
    sc = load_scenario(str(path))
    assert Path(sc.machine.fmu) == (tmp_path / "plant.fmu").resolve()
    (tmp_path / "plant.fmu").unlink()
    with pytest.raises(ScenarioError, match=r"machine.fmu = 'plant.fmu': no such file"):
        load_scenario(str(path))


def test_set_indexes_the_axes(tmp_path: Path) -> None:
    sc = load_scenario("rackpinion", ["axes.1.node_id=5"])
    assert [ax.node_id for ax in sc.axes] == [1, 5]
    with pytest.raises(ScenarioError, match=r"axes.2 indexes a list of 2 item\(s\)"):
        load_scenario("rackpinion", ["axes.2.node_id=5"])


@pytest.mark.parametrize(("axes", "body", "named"), [
    ("", "", "no \\[\\[axes\\]\\]"),
    (AXIS.format(name="x", node=1) + AXIS.format(name="y", node=1), "",
     "axes\\[1\\] \\(y\\).node_id = 1 is also the node ID of axes\\[0\\]"),
    (AXIS.format(name="x", node=127), "", "is cnc.node_id"),
    (AXIS.format(name="x y", node=1), "", "axes\\[0\\].name = 'x y'"),
    (None, "[cnc]\nheartbeat_ms = 0\n", "drive.heartbeat_consumer_ms"),
    (AXIS.format(name="x", node=1) + AXIS.format(name="y", node=2)
     + AXIS.format(name="x", node=3), "", "must follow each other"),
])
def test_bad_axes_are_named(tmp_path: Path, axes: str | None, body: str, named: str) -> None:
    with pytest.raises(ScenarioError, match=named):
        load_scenario(str(write(tmp_path, body, axes)))


def test_fast_path_needs_a_firmware_prefix(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"axes\[0\] \(x\).firmware_prefix is empty"):
        load_scenario(str(write(tmp_path, "")), ['machine.firmware_path="fast"'])


def test_machine_type_is_looked_up_in_the_registry() -> None:
    with pytest.raises(ScenarioError, match="known: .*torque_axes"):
        machine_type("gantry")
    with pytest.raises(ScenarioError, match="machine.drive_type = 'servo'.*hydraulic"):
        load_machine("pressbrake", ['machine.drive_type="servo"'], check_fmu=False)


def test_the_machine_type_turns_its_own_units_into_drive_settings() -> None:
    """The rack-and-pinion's paper settings become the drives' gains on both sides of the
    bus (the machine and our CNC load the same effective file)."""
    raw = load_scenario("rackpinion", ["rackpinion.Kp_Nms_rad=5"])
    sc = load_machine("rackpinion", ["rackpinion.Kp_Nms_rad=5"], check_fmu=False)
    r = sc.plant.get("r_pinion", 0.002)
    assert raw.drive.gains.Kp != sc.drive.gains.Kp
    assert sc.drive.gains.Kp == pytest.approx(5 / r)
    assert sc.plant["pl_enable"] is True
    assert machine_type("rackpinion").effective(sc) == sc  # idempotent


def test_cosim_list_shows_types_and_machines(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "torque_axes" in out and "drives y1@1, y2@2" in out


def test_the_command_line_starts_without_the_analysis_stack() -> None:
    """``cosim machine``, ``cnc``, ``busload`` ... and a loaded machine file need no
    python-control, SciPy, matplotlib or Rerun: the machine types load their jobs when they
    run (the serving process starts in a fraction of a second, also in an emulated VM)."""
    import subprocess
    import sys

    script = (
        "import sys, cosim.cli\n"
        "cosim.cli.build_parser()\n"
        "from cosim.machines import load_machine\n"
        "load_machine('ballscrew')\n"
        "print(sorted(m for m in ('control', 'scipy', 'matplotlib', 'rerun') "
        "if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_a_drive_can_have_its_own_pdo_mapping() -> None:
    """``[[axes]] tpdo`` overrides ``drive.tpdo`` for that drive: the shipped rack and
    pinion's slave sends TPDO1 only, the master keeps TPDO2 (velocity and the scale its
    position loop closes on); a bad item is named by its axis."""
    from cosim.cnc.scenario_drives import drive_config_of, feed_constants_of
    from drivers.cia402 import OperationMode

    sc = load_machine("rackpinion", [], check_fmu=False)
    feeds = feed_constants_of(sc)
    master, slave = (drive_config_of(sc, OperationMode.CSV, i, feed_m_per_rev=feeds[i])
                     for i in (0, 1))
    assert slave.tpdos == (((0x6041, 0, 16), (0x6064, 0, 32), (0x6077, 0, 16)),)
    assert len(master.tpdos) == 2 and (0x60E4, 1) in {e[:2] for e in master.tpdos[1]}
    with pytest.raises(ScenarioError, match=r"axes\[1\]\.tpdo\[0\]\[1\] = 'junk'"):
        load_scenario("rackpinion", ['axes.1.tpdo=[["0x6041.0:16", "junk"]]'])
