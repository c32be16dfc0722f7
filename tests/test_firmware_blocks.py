"""Firmware blocks (fmus.firmware_templates, fmus.firmware_blocks): written once, expanded per
prefix, refused when declared wrongly, and their value rules are the ones the C firmware checks.

The three plants embed firmware: ballscrew one drive (``fw_``), rackpinion two (``fw1_``,
``fw2_``), pressbrake two hydraulic axes (``hy1_``, ``hy2_``).
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from cosim.errors import FmuCallError
from cosim.fmu import FmuSlave
from fmus.build import FMUS_DIR, ensure_fmu
from fmus.errors import VariableTableError
from fmus.firmware_blocks import FirmwareBlock
from fmus.firmware_templates import (
    FirmwareTemplate,
    Limit,
    firmware_templates,
    load_templates,
    template_limits,
)
from fmus.model_variables_c import c_header
from fmus.variable_table import VariableTable, load_table

PLANTS = ("ballscrew", "rackpinion", "pressbrake")
TICK_NS = 125_000
#: What the C firmware checked before its rules moved into the template.
DRIVE_RULES = {
    "Kp": ">= 0", "Ki": ">= 0", "Ka": "> 0", "Kt": "> 0", "torque_limit": "> 0",
    "acc_gain": ">= 0", "current_tau": ">= 0", "Kv_pos": ">= 0", "feedback_scale": "> 0",
    "encoder_counts": "> 0",
}  # fmt: skip
HYDRAULIC_RULES = {
    "Kv": ">= 0", "Ki": ">= 0", "K_valve": "> 0", "p_supply_nom": "> 0", "dp_min": "> 0",
    "K_dpf": ">= 0", "tau_dpf": "> 0", "e_band": "> 0", "K_pl": "> 0", "p_limit": "> 0",
}  # fmt: skip


@pytest.fixture(scope="module")
def tables() -> dict[str, VariableTable]:
    return {p: load_table(FMUS_DIR / p / "variables.toml") for p in PLANTS}


def _records(
    table: VariableTable, block: FirmwareBlock, template: FirmwareTemplate
) -> list[dict[str, object]]:
    """The block's variables with the prefix taken off the names, value references as
    offsets in their section, and the instance's text put back as {placeholders}."""
    by_name = table.by_name()
    out = []
    for tv in template.variables:
        names = (
            [f"{tv.member}_{k + 1}" for k in range(tv.count)] if tv.count else [tv.member]
        )
        for k, member in enumerate(names):
            var = by_name[block.prefix + member]
            assert var.vr == block.vr_bases[tv.section] + tv.offset + k, var.name
            description = var.description
            for key, value in sorted(block.text.items(), key=lambda kv: -len(kv[1])):
                description = description.replace(value, "{" + key + "}")
            out.append(
                {
                    "member": member,
                    "section": tv.section,
                    "offset": var.vr - block.vr_bases[tv.section],
                    "type": var.type,
                    "causality": var.causality,
                    "variability": var.variability,
                    "start": var.start,
                    "unit": var.unit,
                    "min": var.min,
                    "max": var.max,
                    "description": description,
                }
            )
    return out


_STRUCTURE = ("member", "section", "offset", "type", "causality", "variability", "min", "max")


# ---------------------------------------------------------------------- the plants' blocks


def test_the_plants_declare_their_firmware_blocks(tables: dict[str, VariableTable]) -> None:
    prefixes = {p: [(b.template, b.prefix) for b in t.blocks] for p, t in tables.items()}
    assert prefixes == {
        "ballscrew": [("drive_firmware", "fw_")],
        "rackpinion": [("drive_firmware", "fw1_"), ("drive_firmware", "fw2_")],
        "pressbrake": [("hydraulic_axis", "hy1_"), ("hydraulic_axis", "hy2_")],
    }


def test_every_block_holds_exactly_its_template(tables: dict[str, VariableTable]) -> None:
    templates = firmware_templates()
    for plant, table in tables.items():
        for block in table.blocks:
            records = _records(table, block, templates[block.template])
            assert [block.prefix + str(r["member"]) for r in records] == list(block.variables)
            others = [v.name for v in table.variables if v.name.startswith(block.prefix)]
            assert sorted(others) == sorted(block.variables), plant


def test_blocks_of_one_declaration_are_identical_up_to_the_prefix(
    tables: dict[str, VariableTable],
) -> None:
    """fw1_ and fw2_ (and hy1_ and hy2_) differ in their prefix, their value-reference
    bases and their text (motor 1 / motor 2) only."""
    templates = firmware_templates()
    compared = 0
    for plant, table in tables.items():
        by_declaration: dict[int, list[FirmwareBlock]] = {}
        for block in table.blocks:
            by_declaration.setdefault(block.declaration, []).append(block)
        for blocks in by_declaration.values():
            first = _records(table, blocks[0], templates[blocks[0].template])
            for other in blocks[1:]:
                assert _records(table, other, templates[other.template]) == first, plant
                compared += 1
    assert compared == 2  # rackpinion fw2_ against fw1_, pressbrake hy2_ against hy1_


def test_blocks_of_one_template_share_its_structure_in_every_plant(
    tables: dict[str, VariableTable],
) -> None:
    """Across plants the start values, units and descriptions may differ (the plant's
    tuning and velocity unit); names, types, causality, variability, the ranges from the
    limits and the value-reference layout do not."""
    templates = firmware_templates()
    structure: dict[str, list[tuple[object, ...]]] = {}
    for table in tables.values():
        for block in table.blocks:
            records = _records(table, block, templates[block.template])
            shape = [tuple(r[k] for k in _STRUCTURE) for r in records]
            assert structure.setdefault(block.template, shape) == shape, block.prefix
    assert set(structure) == {"drive_firmware", "hydraulic_axis"}


def test_ranges_in_the_xml_follow_from_the_limits(tables: dict[str, VariableTable]) -> None:
    by_name = tables["rackpinion"].by_name()
    assert by_name["fw2_Kp"].min == 0.0  # >= 0
    assert by_name["fw2_Ka"].min is None  # > 0 has no inclusive FMI bound on a Real
    assert by_name["fw2_encoder_counts"].min == 1  # > 0 on an Integer
    assert by_name["fw2_exc_16"].vr == 305


# ---------------------------------------------------------------------- the value rules


def test_template_limits_are_the_firmware_rules() -> None:
    assert {m: lim.rule for m, lim in template_limits("drive_firmware").items()} == DRIVE_RULES
    assert {m: lim.rule for m, lim in template_limits("hydraulic_axis").items()} == (
        HYDRAULIC_RULES
    )
    with pytest.raises(KeyError, match="no firmware template 'servo'.*drive_firmware"):
        template_limits("servo")


def test_limit_semantics() -> None:
    positive = Limit(0.0, lower_strict=True)
    assert not positive.admits(0.0) and positive.admits(5e-324)
    assert not positive.admits(math.nan) and not positive.admits(math.inf)
    assert Limit(0.0).admits(0.0) and not Limit(0.0).admits(-1e-300)
    assert positive.fmi_bounds("Real") == (None, None)
    assert positive.fmi_bounds("Integer") == (1, None)
    band = Limit(0.0, False, 1.0, True)
    assert band.rule == ">= 0 and < 1"
    assert band.admits(0.0) and not band.admits(1.0)
    assert band.c_condition("x", "Real") == "((x) >= 0.0 && (x) < 1.0)"


def test_generated_header_carries_the_rules_for_the_c_checks(
    tables: dict[str, VariableTable],
) -> None:
    header = c_header(tables["pressbrake"], "{guid}")
    # every plant's header has every template's rules: drive_firmware.c is in every FMU
    assert "#define DRIVE_FIRMWARE_LIMIT_OK_Ka(x) (isfinite((double)(x)) && ((x) > 0.0))" in header
    assert '#define DRIVE_FIRMWARE_LIMIT_RULE_Ka "must be > 0"' in header
    assert "#define HYDRAULIC_AXIS_LIMIT_OK_K_dpf(x) (isfinite((double)(x)) && ((x) >= 0.0))" in (
        header
    )
    assert "X(encoder_counts)" in header


def _violation(limit: Limit) -> float:
    """A value just outside a lower bound."""
    assert limit.lower is not None
    return float(limit.lower) if limit.lower_strict else float(limit.lower) - 1.0


@pytest.mark.parametrize("member", list(DRIVE_RULES))
def test_c_drive_firmware_checks_each_template_limit(member: str) -> None:
    limit = template_limits("drive_firmware")[member]
    bad = _violation(limit)
    with FmuSlave(ensure_fmu("ballscrew")) as fmu:
        fmu.initialize()
        value = int(bad) if member == "encoder_counts" else bad
        with pytest.raises(FmuCallError, match=rf"fw_{member} = {bad:g} must be {limit.rule}"):
            fmu.set(f"fw_{member}", value)


@pytest.mark.parametrize("member", list(HYDRAULIC_RULES))
def test_c_hydraulic_axis_checks_each_template_limit(member: str) -> None:
    limit = template_limits("hydraulic_axis")[member]
    bad = _violation(limit)
    with FmuSlave(ensure_fmu("pressbrake")) as fmu:
        fmu.set("hy2_enable", True)
        fmu.initialize()
        fmu.set(f"hy2_{member}", bad)
        with pytest.raises(FmuCallError, match=rf"hy2_{member} = {bad:g} must be {limit.rule}"):
            fmu.do_step(TICK_NS)


# ---------------------------------------------------------------------- bad declarations

_HEAD = """modelIdentifier = "t"
tick_s = 1e-4
variables = [
  { name = "tick", vr = 1, type = "Real", causality = "parameter" },
  { name = "max_substep", vr = 2, type = "Real", causality = "parameter", start = 1e-5 },
PLANT_ROWS]
"""
_VR1 = "{ parameters = 100, commands = 200, excitation = 220, status = 300 }"
_VR2 = "{ parameters = 120, commands = 240, excitation = 260, status = 301 }"
_START = (
    "start = { Kp = 1.0, Ki = 1.0, Ka = 1.0, Kt = 1.0, torque_limit = 1.0, "
    "feedback_scale = 1.0, encoder_counts = 1024 }"
)
_DRIVE = f"""
[[firmware]]
template = "drive_firmware"
instances = [
  {{ prefix = "fw1_", vr = {_VR1}, text = {{ torque_input = "T1" }} }},
  {{ prefix = "fw2_", vr = {_VR2}, text = {{ torque_input = "T2" }} }},
]
{_START}
"""


def _write(tmp_path: Path, firmware: str = _DRIVE, plant_rows: str = "") -> Path:
    path = tmp_path / "variables.toml"
    path.write_text(_HEAD.replace("PLANT_ROWS", plant_rows) + firmware)
    return path


def test_a_minimal_declaration_expands_in_value_reference_order(tmp_path: Path) -> None:
    table = load_table(_write(tmp_path, plant_rows='  { name = "y", vr = 250, type = "Real", '
                                                  'causality = "output" },\n'))
    names = [v.name for v in table.variables]
    assert names[:3] == ["tick", "max_substep", "fw1_enable"]
    # fw2_ commands (240..) come before the plant row at vr 250, fw1_ status (300) after it
    assert names.index("fw2_exc_point") < names.index("y") < names.index("fw2_exc_1")
    assert names[-2:] == ["fw1_torque_limited", "fw2_torque_limited"]
    assert table.by_name()["fw2_enable"].description == (
        "run the embedded firmware (else the input T2 drives the motor)"
    )


@pytest.mark.parametrize(
    ("firmware", "match"),
    [
        (_DRIVE.replace('"drive_firmware"', '"servo_drive"'),
         (r"firmware\[0\]: template = 'servo_drive' is not a firmware template of "
          r"firmware_blocks\.toml; known: \['drive_firmware', 'hydraulic_axis'\]")),
        (_DRIVE.replace('prefix = "fw2_"', 'prefix = "fw1_"'),
         (r"firmware\[0\]\.instances\[1\] \(fw1_\): duplicate prefix: 'fw1_' is already used "
          r"by firmware\[0\]\.instances\[0\]")),
        (_DRIVE + '\n[[firmware]]\ntemplate = "hydraulic_axis"\ninstances = [{ prefix = "fw2_", '
         'vr = { parameters = 400, commands = 420, status = 440 }, text = { axis = "Y", '
         'valve_input = "u" } }]\n',
         (r"firmware\[1\]\.instances\[0\] \(fw2_\): duplicate prefix: 'fw2_' is already used "
          r"by firmware\[0\]\.instances\[1\]")),
        (_DRIVE.replace(", status = 300 }", " }"),
         r"instances\[0\] \(fw1_\): vr must give the base of each section .*missing \['status'\]"),
        (_DRIVE.replace("Kp = 1.0, ", ""),
         (r"\(fw1_Kp\): template 'drive_firmware' has no start value for 'Kp'; give it in "
          r"firmware\[0\]\.start")),
        (_DRIVE.replace("Ka = 1.0", "Ka = 0.0"),
         r"\(fw1_Ka\): start = 0.0 must be > 0 \(the limit\)"),
        (_DRIVE.replace("Kp = 1.0", "Kq = 1.0"),
         r"firmware\[0\]: start: \['Kq'\] not in the template"),
        (_DRIVE.replace('text = { torque_input = "T1" }', "text = {}"),
         r"\(fw1_enable\): the description uses \{torque_input\}; give it in the instance's text"),
        (_DRIVE.replace('{ torque_input = "T1" }', '{ torque_input = "T1", drvie = "m" }'),
         r"\(fw1_\): text \['drvie'\] is used by no description"),
        (_DRIVE.replace('prefix = "fw1_"', 'prefix = "1fw_"'),
         r"instances\[0\]: prefix = '1fw_' must be a C identifier"),
        (_DRIVE.replace("template =", "templat = 1\ntemplate ="),
         r"firmware\[0\]: unknown key\(s\) \['templat'\]"),
        (_DRIVE + '[firmware.unit]\nmode = "s"\n',
         r"\(fw1_mode\): unit = 's' is only allowed on a Real"),
    ],
)  # fmt: skip
def test_bad_declarations_are_refused_with_a_clear_error(
    tmp_path: Path, firmware: str, match: str
) -> None:
    with pytest.raises(VariableTableError, match=match) as info:
        load_table(_write(tmp_path, firmware))
    assert str(tmp_path) in str(info.value)


def test_block_rows_clash_with_plant_rows_like_any_rows(tmp_path: Path) -> None:
    row = '  { name = "x", vr = 101, type = "Real", causality = "output" },\n'
    clash = r"\(fw1_Kp\): value reference 101 already used by 'x'"
    with pytest.raises(VariableTableError, match=clash):
        load_table(_write(tmp_path, plant_rows=row))
    row = '  { name = "fw2_Kp", vr = 5, type = "Real", causality = "output" },\n'
    with pytest.raises(VariableTableError, match=r"\(fw2_Kp\): duplicate"):
        load_table(_write(tmp_path, plant_rows=row))


@pytest.mark.parametrize(
    ("row", "match"),
    [
        ('limit = "=> 0"', r"limit rule '=> 0' must be"),
        ('limit = ["> 0", ">= 1"]', r"has two lower bounds"),
        ('limit = ["> 1", "< 1"]', r"admits no value"),
        ('limit = "> 0", min = 0.0', r"give a limit or min/max, not both"),
        ('limit = "> 0", start = 0.0', r"start = 0.0 must be > 0"),
        ('section = "nowhere"', r"section = 'nowhere' must be one of \['a'\]"),
    ],
)
def test_bad_templates_are_refused(tmp_path: Path, row: str, match: str) -> None:
    base = {"name": '"g"', "section": '"a"', "vr": "0", "type": '"Real"',
            "causality": '"parameter"', "variability": '"tunable"'}  # fmt: skip
    key = row.split(" =")[0]
    fields = ", ".join(f"{k} = {v}" for k, v in base.items() if k != key)
    path = tmp_path / "blocks.toml"
    path.write_text(f'[t]\nsections = ["a"]\nvariables = [{{ {fields}, {row} }}]\n')
    with pytest.raises(VariableTableError, match=match):
        load_templates(path)
