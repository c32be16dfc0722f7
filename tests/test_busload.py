"""Bus load (drivers.busload) against hand-computed bit counts."""

from __future__ import annotations

import warnings

import can
import pytest

from drivers.busload import (
    FIT_LOAD_LIMIT_PERCENT,
    LOAD_TABLE_HEADER,
    PACKING_PER_PDO,
    PACKING_TPDOS_PACKED,
    STANDARD_CONFIGURATIONS,
    BusConfiguration,
    BusCycleWarning,
    BusLoadMeter,
    BusLoadWarning,
    CycleBudget,
    FdFrameBits,
    PeriodicFrame,
    bus_load_percent,
    bus_load_table,
    classic_frame_bits,
    cycle_load,
    fd_frame_bits,
    fd_length,
    format_load_table,
    message_bits,
)
from drivers.errors import BusConfigError, DriversError

# Classic CAN, worst case g + 8n + 13 + floor((g + 8n - 1)/4), g = 34 (11-bit) / 54 (29-bit):
#   8 bytes, 11-bit: 34 + 64 + 13 + floor(97/4) = 111 + 24 = 135  (the textbook 135 bits)
#   6 bytes, 11-bit: 34 + 48 + 13 + floor(81/4) =  95 + 20 = 115
#   0 bytes, 11-bit: 34 +  0 + 13 + floor(33/4) =  47 +  8 =  55  (SYNC)
#   8 bytes, 29-bit: 54 + 64 + 13 + floor(117/4) = 131 + 29 = 160
#   1 byte,  11-bit: 34 +  8 + 13 + floor(41/4) =  55 + 10 =  65  (heartbeat)


@pytest.mark.parametrize(
    ("n_bytes", "extended", "stuffing", "bits"),
    [
        (8, False, True, 135),
        (6, False, True, 115),
        (0, False, True, 55),
        (1, False, True, 65),
        (8, True, True, 160),
        (8, False, False, 111),
        (0, True, False, 67),
    ],
)
def test_classic_frame_bits(n_bytes: int, extended: bool, stuffing: bool, bits: int) -> None:
    assert classic_frame_bits(n_bytes, extended=extended, stuffing=stuffing) == bits


def test_classic_frame_rejects_bad_length() -> None:
    with pytest.raises(ValueError, match="9 bytes"):
        classic_frame_bits(9)


def test_fd_frame_bits_by_phase() -> None:
    # 64 bytes, 11-bit ID, BRS. Nominal: arbitration 17 + floor(16/4) = 4 stuff bits, tail 13
    # (CRC delimiter, ACK 2, EOF 7, IFS 3) -> 34. Data: ESI+DLC 5, data 512, dynamic stuffing
    # floor((17+5+512-1)/4) - 4 = 129, CRC field 4 + 21 = 25, fixed stuff 1 + floor(24/4) = 7
    # -> 678.
    assert fd_frame_bits(64) == FdFrameBits(nominal_bits=34, data_bits=678)
    # 8 bytes: dynamic floor(85/4) - 4 = 17, CRC field 4 + 17 = 21, fixed 1 + floor(20/4) = 6
    # -> 5 + 64 + 17 + 21 + 6 = 113.
    assert fd_frame_bits(8) == FdFrameBits(nominal_bits=34, data_bits=113)
    # Without BRS everything runs at the nominal rate.
    assert fd_frame_bits(8, brs=False) == FdFrameBits(nominal_bits=147, data_bits=0)
    # 64 bytes at 1 / 5 Mbit/s: 34 µs + 678/5 µs = 169.6 µs.
    assert fd_frame_bits(64).duration_s(1_000_000, 5_000_000) == pytest.approx(169.6e-6)
    with pytest.raises(ValueError, match="13 bytes"):
        fd_frame_bits(13)


def test_message_bits_follow_frame_flags() -> None:
    classic = can.Message(arbitration_id=0x183, is_extended_id=False, data=bytes(8))
    remote = can.Message(arbitration_id=0x183, is_extended_id=False, is_remote_frame=True, dlc=8)
    fd = can.Message(arbitration_id=0x183, is_extended_id=False, is_fd=True,
                     bitrate_switch=True, data=bytes(64))
    assert message_bits(classic) == FdFrameBits(135, 0)
    assert message_bits(remote) == FdFrameBits(55, 0)  # no data field on the wire
    assert message_bits(fd) == FdFrameBits(34, 678)


def _axis_frames(axis: str) -> list[PeriodicFrame]:
    # The default telegrams of one axis at 1 ms: RPDO1 6 bytes, TPDO1 and TPDO2 8 bytes.
    return [
        PeriodicFrame(f"{axis}.RPDO1", 6, 1e-3),
        PeriodicFrame(f"{axis}.TPDO1", 8, 1e-3),
        PeriodicFrame(f"{axis}.TPDO2", 8, 1e-3),
    ]


def test_load_of_one_and_two_axes_at_1_Mbit() -> None:
    sync = PeriodicFrame("SYNC", 0, 1e-3)
    # (115 + 135 + 135 + 55) bits per ms at 1 Mbit/s = 44.0 %
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert bus_load_percent([sync, *_axis_frames("X")], 1_000_000) == pytest.approx(44.0)
    # two axes: (2·385 + 55) / 1000 = 82.5 % > 80 %: warned
    with pytest.warns(BusLoadWarning, match="82.5 %"):
        load = bus_load_percent([sync, *_axis_frames("X"), *_axis_frames("Y")], 1_000_000)
    assert load == pytest.approx(82.5)
    # one axis at 500 kbit/s: 88 %
    with pytest.warns(BusLoadWarning):
        assert bus_load_percent([sync, *_axis_frames("X")], 500_000) == pytest.approx(88.0)
    assert issubclass(BusLoadWarning, DriversError) and issubclass(BusLoadWarning, UserWarning)


def test_periodic_frame_validation() -> None:
    with pytest.raises(ValueError, match="period_s"):
        PeriodicFrame("bad", 8, 0.0)
    with pytest.raises(ValueError, match="bit rates"):
        bus_load_percent([], 0)


def _feed(meter: BusLoadMeter, n_axes: int, cycles: int) -> None:
    for k in range(cycles):
        t = k * 1e-3
        meter.on_message_received(can.Message(arbitration_id=0x80, is_extended_id=False,
                                              timestamp=t))
        for axis in range(n_axes):
            node = axis + 1
            for cob, size in ((0x200, 6), (0x180, 8), (0x280, 8)):
                meter.on_message_received(can.Message(
                    arbitration_id=cob + node, is_extended_id=False, data=bytes(size),
                    timestamp=t,
                ))


def test_meter_measures_load_over_sim_time() -> None:
    meter = BusLoadMeter(1_000_000, window_s=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _feed(meter, n_axes=1, cycles=300)
        meter.stop()
    assert [w.frames for w in meter.windows] == [400, 400, 400]
    assert [w.load_percent for w in meter.windows] == pytest.approx([44.0] * 3)
    assert meter.windows[1].start_s == pytest.approx(0.1)
    assert meter.total_frames == 1200
    # mean over the 0.3 s simulated
    assert meter.mean_percent(0.3) == pytest.approx(44.0)


def test_bring_up_before_the_first_sync_is_counted_apart() -> None:
    """500 SDO request/response pairs at t = 0 (the bring-up has no simulation time): in a
    100 ms window they would read as 130 %; they are counted apart, and the windows and the
    mean are those of the cyclic exchange alone."""
    meter = BusLoadMeter(1_000_000, window_s=0.1)
    for _ in range(500):
        for cob in (0x601, 0x581):
            meter.on_message_received(can.Message(arbitration_id=cob, is_extended_id=False,
                                                  data=bytes(8), timestamp=0.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no BusLoadWarning for the bring-up burst
        _feed(meter, n_axes=1, cycles=300)
        meter.stop()
    assert meter.setup_frames == 1000
    assert meter.setup_time_s == pytest.approx(1000 * 135e-6)  # 8-byte frames, 135 bits
    assert [w.load_percent for w in meter.windows] == pytest.approx([44.0] * 3)
    assert meter.total_frames == 1200
    assert meter.mean_percent(0.3) == pytest.approx(44.0)


def test_meter_warns_above_80_percent() -> None:
    meter = BusLoadMeter(1_000_000, window_s=0.1)
    with pytest.warns(BusLoadWarning, match="82.5 %"):
        _feed(meter, n_axes=2, cycles=150)
    assert meter.peak_percent == pytest.approx(82.5)


# ---------------------------------------------------------------------------------------
# Cycle budget over classic CAN and CAN FD.
#
# Hand counts used below (worst-case stuffing, formulas in the module docstring):
#   classic, 11-bit ID: SYNC 0 B 55, heartbeat 1 B 65, RPDO 6 B 115, TPDO 8 B 135 bits.
#   FD with BRS, 11-bit ID, nominal part always 17 + floor(16/4) + 13 = 34 bits; data part
#   5 + 8n + (floor((22 + 8n - 1)/4) - 4) + (4 + crc) + (1 + floor((4 + crc - 1)/4)):
#     6 B:  5 + 48 + (17 - 4) + 21 + 6 =  93
#     8 B:  5 + 64 + (21 - 4) + 21 + 6 = 113
#    16 B:  5 + 128 + (37 - 4) + 21 + 6 = 193   (two 8-byte TPDOs packed, CRC-17 up to 16 B)


def _ballscrew_budget() -> CycleBudget:
    """One CSV axis at 1 ms: RPDO1 6 B, TPDO1/2 8 B, SYNC, heartbeat at 100 ms."""
    return CycleBudget(
        1e-3,
        tuple(_axis_frames("x")),
        (PeriodicFrame("SYNC", 0, 1e-3), PeriodicFrame("x.heartbeat", 1, 0.1)),
        (("x.TPDO1", "x.TPDO2"),),
    )


@pytest.mark.parametrize(("n", "length"), [(0, 0), (6, 6), (8, 8), (9, 12), (13, 16),
                                           (16, 16), (17, 20), (25, 32), (33, 48), (64, 64)])
def test_fd_length_pads_to_the_next_fd_dlc(n: int, length: int) -> None:
    assert fd_length(n) == length


def test_fd_length_and_configuration_validation() -> None:
    for bad in (-1, 65):
        with pytest.raises(BusConfigError, match=str(bad)):
            fd_length(bad)
    with pytest.raises(BusConfigError, match="bitrate=0"):
        BusConfiguration(0)
    with pytest.raises(BusConfigError, match="data_bitrate=250000"):
        BusConfiguration(500_000, 250_000)
    assert issubclass(BusConfigError, ValueError)


def test_fd_frame_bits_of_the_pdo_lengths() -> None:
    assert fd_frame_bits(6) == FdFrameBits(34, 93)
    assert fd_frame_bits(16) == FdFrameBits(34, 193)


def test_standard_configurations_are_the_issue_s_list() -> None:
    assert [c.label for c in STANDARD_CONFIGURATIONS] == [
        "classic 125 kbit/s", "classic 250 kbit/s", "classic 500 kbit/s",
        "classic 800 kbit/s", "classic 1 Mbit/s",
        "FD 500 kbit/s / 2 Mbit/s", "FD 500 kbit/s / 5 Mbit/s", "FD 500 kbit/s / 8 Mbit/s",
        "FD 1 Mbit/s / 2 Mbit/s", "FD 1 Mbit/s / 5 Mbit/s", "FD 1 Mbit/s / 8 Mbit/s",
    ]
    assert FIT_LOAD_LIMIT_PERCENT == 80.0


def test_ballscrew_at_125_kbit_does_not_fit_a_1_ms_cycle() -> None:
    row = cycle_load(_ballscrew_budget(), BusConfiguration(125_000))
    # per cycle SYNC 55 + RPDO 115 + 2 TPDO 135 = 440 bits = 3520 µs at 125 kbit/s -> 352 %,
    # heartbeat 65 bits = 520 µs per 100 ms -> 0.52 %: 352.52 %.
    assert row.load_percent == pytest.approx(352.52)
    # worst case: the heartbeat in the same cycle, 505 bits = 4040 µs > 1000 µs
    assert row.worst_case_us == pytest.approx(4040.0)
    assert row.frames_per_cycle == 5
    assert row.cycle_us == pytest.approx(1000.0)
    assert not row.fits
    assert row.verdict == "no: worst case 4040.0 µs > 1000 µs cycle, load 352.52 % > 80 %"


def test_ballscrew_at_800_kbit_and_1_Mbit_fits() -> None:
    b = _ballscrew_budget()
    r800 = cycle_load(b, BusConfiguration(800_000))
    # 440 bits / 800 kbit/s = 550 µs -> 55 %, heartbeat 81.25 µs / 100 ms -> 0.08125 %
    assert r800.load_percent == pytest.approx(55.08125)
    assert r800.worst_case_us == pytest.approx(505 / 0.8)
    r1m = cycle_load(b, BusConfiguration(1_000_000))
    assert (r1m.load_percent, r1m.worst_case_us) == pytest.approx((44.065, 505.0))
    assert r800.fits and r1m.fits and r1m.verdict == "yes"


def test_ballscrew_on_fd_500k_2M_per_pdo_and_packed() -> None:
    b = _ballscrew_budget()
    fd = BusConfiguration(500_000, 2_000_000)
    row = cycle_load(b, fd)
    # RPDO 6 B: 34/0.5 + 93/2 = 68 + 46.5 = 114.5 µs; TPDO 8 B: 68 + 56.5 = 124.5 µs;
    # SYNC and heartbeat stay classic: 55/0.5 = 110 µs, 65/0.5 = 130 µs.
    # cycle 110 + 114.5 + 2·124.5 = 473.5 µs -> 47.35 %, + 130 µs / 100 ms = 0.13 %
    assert row.packing == PACKING_PER_PDO
    assert row.load_percent == pytest.approx(47.48)
    assert row.worst_case_us == pytest.approx(603.5)
    assert row.fits and row.data_bitrate == 2_000_000
    packed = cycle_load(b, fd, packed=True)
    # both TPDOs as one 16-byte FD frame: 68 + 193/2 = 164.5 µs instead of 249 µs
    assert packed.packing == PACKING_TPDOS_PACKED
    assert packed.frames_per_cycle == 4
    assert packed.worst_case_us == pytest.approx(603.5 - 249.0 + 164.5)
    assert packed.load_percent == pytest.approx(38.9 + 0.13)
    frames = b.frames(fd, packed=True)
    assert [(f.name, f.n_bytes, f.fd) for f in frames] == [
        ("x.RPDO1", 6, True), ("x.TPDO1+x.TPDO2", 16, True), ("SYNC", 0, False),
        ("x.heartbeat", 1, False),
    ]


def test_worst_case_alone_can_fail_the_fit() -> None:
    # 1 Mbit/s: 440 µs of PDOs + SYNC per cycle, and ten 100 ms heartbeats that may all fall
    # into one cycle: 440 + 10·65 = 1090 µs > 1000 µs although the load is 44 + 0.65 %.
    hb = tuple(PeriodicFrame(f"n{i}.heartbeat", 1, 0.1) for i in range(10))
    b = CycleBudget(1e-3, tuple(_axis_frames("x")), (PeriodicFrame("SYNC", 0, 1e-3), *hb))
    row = cycle_load(b, BusConfiguration(1_000_000))
    assert row.load_percent == pytest.approx(44.65)
    assert row.worst_case_us == pytest.approx(1090.0)
    assert not row.fits
    assert row.verdict == "no: worst case 1090.0 µs > 1000 µs cycle"


def test_frames_faster_than_the_cycle_count_each_time() -> None:
    # a 6-byte frame every 0.5 ms in a 1 ms cycle: twice, 2·115 µs at 1 Mbit/s, 23 %
    b = CycleBudget(1e-3, (PeriodicFrame("fast", 6, 0.5e-3),))
    row = cycle_load(b, BusConfiguration(1_000_000))
    assert row.frames_per_cycle == 2
    assert row.worst_case_us == pytest.approx(230.0)
    assert row.load_percent == pytest.approx(23.0)


def test_table_rows_order_configured_and_warnings() -> None:
    b = _ballscrew_budget()
    with pytest.warns(BusCycleWarning) as record:
        rows = bus_load_table(b, configured=BusConfiguration(1_000_000))
    # 5 classic rows, then per FD configuration a per-PDO and a packed row
    assert len(rows) == 5 + 2 * 6
    assert [r.configured for r in rows].count(True) == 1
    assert rows[4].configured and rows[4].configuration == "classic 1 Mbit/s"
    assert [r.packing for r in rows[5:7]] == [PACKING_PER_PDO, PACKING_TPDOS_PACKED]
    # one warning per configuration that does not fit: 125 k, 250 k, 500 k
    messages = [str(w.message) for w in record]
    assert len(messages) == 3
    assert messages[0] == ("classic 125 kbit/s (per PDO): the 1000 µs cycle does not fit: "
                           "worst case 4040.0 µs, load 352.52 % (limit 80 %)")
    assert "classic 500 kbit/s" in messages[2] and "1010.0 µs" in messages[2]
    assert issubclass(BusCycleWarning, BusLoadWarning)
    assert issubclass(BusCycleWarning, UserWarning)


def test_table_adds_a_non_standard_configured_bitrate_first() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rows = bus_load_table(_ballscrew_budget(), configured=BusConfiguration(400_000),
                              warn=False)
    assert rows[0].configuration == "classic 400 kbit/s" and rows[0].configured
    # 440 bits / 400 kbit/s = 1100 µs: over the cycle
    assert not rows[0].fits
    assert rows[0].load_percent == pytest.approx(110.0 + 65 / 400e3 / 0.1 * 100)
    assert not any(r.configured for r in rows[1:])


def test_no_warning_when_every_configuration_fits() -> None:
    b = CycleBudget(1e-3, (PeriodicFrame("x.RPDO1", 6, 1e-3),),
                    (PeriodicFrame("SYNC", 0, 1e-3),))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rows = bus_load_table(b, pack=True, warn=False)  # no pack groups: no packed rows
    # (55 + 115) bits at 125 kbit/s = 1360 µs: only the 125 k row does not fit
    assert len(rows) == 11 and not rows[0].fits and all(r.fits for r in rows[1:])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fitting = bus_load_table(b, STANDARD_CONFIGURATIONS[1:])
    assert all(r.fits for r in fitting)


def test_markdown_table() -> None:
    rows = bus_load_table(_ballscrew_budget(), [BusConfiguration(125_000),
                                                 BusConfiguration(1_000_000, 5_000_000)],
                          configured=BusConfiguration(125_000), warn=False)
    lines = format_load_table(rows).splitlines()
    assert lines[0] == "| " + " | ".join(LOAD_TABLE_HEADER) + " |"
    assert len(lines) == 2 + 3
    assert lines[2] == ("| classic 125 kbit/s (configured) | per PDO | 5 | 352.52 | 4040.0 | "
                        "1000 | no: worst case 4040.0 µs > 1000 µs cycle, load 352.52 % > 80 % |")
    # FD 1 M / 5 M per PDO: RPDO 34 + 18.6, TPDO 34 + 22.6, SYNC 55 -> 52.6 + 113.2 + 55
    # = 220.8 µs (22.08 %) + 0.065 % heartbeat = 22.145 %; worst 220.8 + 65 = 285.8 µs
    assert rows[1].load_percent == pytest.approx(22.145)
    assert rows[1].worst_case_us == pytest.approx(285.8)
    # 22.145 is stored just below in binary and prints as 22.14
    assert lines[3] == "| FD 1 Mbit/s / 5 Mbit/s | per PDO | 5 | 22.14 | 285.8 | 1000 | yes |"
    # the packed row: TPDOs as one 16-byte frame, 34 + 38.6 = 72.6 µs instead of 113.2 µs
    assert rows[2].worst_case_us == pytest.approx(285.8 - 113.2 + 72.6)


def test_budget_validation() -> None:
    frames = tuple(_axis_frames("x"))
    with pytest.raises(BusConfigError, match="cycle_s=0"):
        CycleBudget(0.0, frames)
    with pytest.raises(BusConfigError, match="'x.TPDO9' is not a PDO"):
        CycleBudget(1e-3, frames, (), (("x.TPDO1", "x.TPDO9"),))
    with pytest.raises(BusConfigError, match="in two groups"):
        CycleBudget(1e-3, frames, (), (("x.TPDO1",), ("x.TPDO1", "x.TPDO2")))
    with pytest.raises(BusConfigError, match="classic frames"):
        CycleBudget(1e-3, (PeriodicFrame("fd", 12, 1e-3, fd=True),))
    b = CycleBudget(1e-3, frames, (), (("x.TPDO1", "x.TPDO2"),))
    with pytest.raises(BusConfigError, match="packing needs CAN FD"):
        b.frames(BusConfiguration(1_000_000), packed=True)
    many = tuple(PeriodicFrame(f"y.TPDO{i}", 8, 1e-3) for i in range(9))
    big = CycleBudget(1e-3, many, (), (tuple(f.name for f in many),))
    with pytest.raises(BusConfigError, match="72 bytes exceed 64"):
        big.frames(BusConfiguration(1_000_000, 5_000_000), packed=True)


def test_the_meter_keeps_the_latest_windows_and_the_peak_of_all() -> None:
    meter = BusLoadMeter(1_000_000, window_s=0.1, keep_windows=2)
    with pytest.warns(BusLoadWarning):
        _feed(meter, n_axes=2, cycles=150)  # 82.5 % in the first window
    _feed_from = 0.15
    for k in range(300):  # then 300 ms with SYNCs only
        meter.on_message_received(can.Message(arbitration_id=0x80, is_extended_id=False,
                                              timestamp=_feed_from + k * 1e-3))
    meter.stop()
    assert len(meter.windows) == 2  # the latest two
    assert meter.windows[-1].load_percent < 10.0
    assert meter.peak_percent == pytest.approx(82.5)  # of every window
    assert meter.windows_over_limit == 1
