"""Real vendor EDS files load, and each tolerant or strict rule of ``drivers.od.parse_eds``.

The three vendor files are in ``tests/data/eds`` (where they come from: ``SOURCES.md``
there). The rules are tested on small synthetic files, one case each.
"""

from __future__ import annotations

import hashlib
import re
import warnings
from pathlib import Path

import pytest

from drivers.errors import DriversError, EdsWarning
from drivers.od import (
    SERVO_DRIVE_EDS,
    DataType,
    EdsEncodingWarning,
    EdsError,
    EdsObjectWarning,
    EdsUnsetWarning,
    EdsValueWarning,
    ObjectDictionary,
    ValueRangeError,
)

DATA = Path(__file__).parent / "data" / "eds"
TECHNOSOFT = DATA / "technosoft_iPOS.eds"
FAULHABER = DATA / "faulhaber_MCDC_605.3150.68-B-EK-2-60.eds"
YIYOU = DATA / "yiyou_EuServo_V1.4.dcfgen.eds"
VENDOR_FILES = (TECHNOSOFT, FAULHABER, YIYOU)

#: CiA 402 0x6502 bits: PP, VL, PV, TQ, -, HM, IP, CSP, CSV, CST.
PP, PV, TQ, HM, IP, CSP, CSV, CST = (1 << b for b in (0, 2, 3, 5, 6, 7, 8, 9))


def load(path: Path, node_id: int = 1) -> tuple[ObjectDictionary, list[warnings.WarningMessage]]:
    """The object dictionary of ``path`` and every warning its loading gave."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        od = ObjectDictionary.from_eds(path, node_id=node_id)
    return od, caught


def texts(caught: list[warnings.WarningMessage], category: type[Warning]) -> list[str]:
    """Messages of the warnings of exactly ``category``."""
    return [str(w.message) for w in caught if type(w.message) is category]


def categories(caught: list[warnings.WarningMessage]) -> set[type[Warning]]:
    return {w.category for w in caught}


def mapping_of(od: ObjectDictionary, index: int) -> list[tuple[int, int, int]]:
    """The default mapping of a mapping parameter: (index, sub-index, bits) per entry."""
    count = int(od.get(index, 0))
    raws = [int(od.get(index, sub)) for sub in range(1, count + 1)]
    return [(raw >> 16, (raw >> 8) & 0xFF, raw & 0xFF) for raw in raws]


def pdo_objects(od: ObjectDictionary, base: int) -> list[int]:
    return [index for index in od.objects if base <= index < base + 0x200]


# ------------------------------------------------------------------ the vendor files


def test_vendor_files_are_the_published_bytes() -> None:
    sources = (DATA / "SOURCES.md").read_text(encoding="utf-8")
    for path in VENDOR_FILES:
        section = sources.split(f"## {path.name}\n", 1)[1].split("\n## ", 1)[0]
        digest = re.search(r"SHA-256 `([0-9a-f]{64})`", section)
        assert digest is not None, path.name
        data = path.read_bytes()
        assert len(data) < 1_000_000
        assert hashlib.sha256(data).hexdigest() == digest.group(1), f"{path.name} was changed"
        assert b"\r\n" in data  # stored as published, CRLF line ends kept


def test_technosoft_ipos_loads() -> None:
    od, caught = load(TECHNOSOFT)
    # Only missing defaults, which CiA 306 allows: the file used to fail on [2006].
    assert categories(caught) == {EdsUnsetWarning}
    unset = texts(caught, EdsUnsetWarning)
    assert len(unset) == sum(e.unset for e in od) == 137
    assert (
        "technosoft_iPOS.eds [2006]: no DefaultValue; taken as unset (the drive's own value), "
        "held as 1 (its LowLimit)" in unset
    )
    assert any(t.startswith("technosoft_iPOS.eds [6041]: no DefaultValue") for t in unset)
    call = od.entry(0x2006)
    assert call.unset and call.default == call.value == 1 and call.low == 1
    assert call.access == "wo"  # a command: only the write side exists

    for index, access in ((0x6040, "rww"), (0x6041, "ro")):
        entry = od.entry(index)
        assert (entry.data_type, entry.access, entry.pdo_mappable) == (
            DataType.UNSIGNED16, access, True)
        assert entry.unset and entry.default == 0
    modes = int(od.get(0x6502))
    assert modes == 0x001F0065  # PP, PV, HM, IP (+ manufacturer modes): no CSP/CSV/CST
    assert modes & (PP | PV | HM | IP) == PP | PV | HM | IP and modes & (CSP | CSV | CST) == 0
    assert od.entry(0x6060).data_type is DataType.INTEGER8
    assert (od.entry(0x6060).low, od.entry(0x6060).high) == (-128, 127)
    period, time_index = od.entry(0x60C2, 1), od.entry(0x60C2, 2)
    assert (period.data_type, period.access, period.unset) == (DataType.UNSIGNED8, "rww", True)
    assert (time_index.data_type, time_index.access, time_index.unset) == (
        DataType.INTEGER8, "rww", True)
    assert od.entry(0x1006).access == "rw" and od.get(0x1006) == 0
    assert od.get(0x1018, 1) == 0x1A3 and od.entry(0x1018, 2).unset
    for absent in (0x6076, 0x6072, 0x608F, 0x6091, 0x6092, 0x60A8, 0x60A9):
        assert absent not in od.objects

    for base in (0x1400, 0x1600, 0x1800, 0x1A00):
        assert pdo_objects(od, base) == [base + n for n in range(4)]
    assert [od.get(0x1400 + n, 1) for n in range(4)] == [0x201, 0x301, 0x401, 0x501]
    assert [od.get(0x1800 + n, 1) for n in range(4)] == [0x181, 0x281, 0x80000381, 0x80000481]
    assert mapping_of(od, 0x1600) == [(0x6040, 0, 16)]
    assert mapping_of(od, 0x1601) == [(0x6040, 0, 16), (0x6060, 0, 8)]
    assert mapping_of(od, 0x1602) == [(0x6040, 0, 16), (0x607A, 0, 32)]
    assert mapping_of(od, 0x1603) == [(0x6040, 0, 16), (0x60FF, 0, 32)]
    assert mapping_of(od, 0x1A00) == [(0x6041, 0, 16)]
    assert mapping_of(od, 0x1A01) == [(0x6041, 0, 16), (0x6061, 0, 8)]
    assert mapping_of(od, 0x1A02) == [(0x6041, 0, 16), (0x6064, 0, 32)]
    assert mapping_of(od, 0x1A03) == [(0x6041, 0, 16), (0x606C, 0, 32)]
    for index in (*range(0x1600, 0x1604), *range(0x1A00, 0x1A04)):
        assert {e.access for e in od.objects[index].subs.values()} == {"rw"}
        assert sorted(od.objects[index].subs) == list(range(9))


def test_faulhaber_mcdc_loads() -> None:
    od, caught = load(FAULHABER)
    assert categories(caught) == {EdsUnsetWarning}
    unset = texts(caught, EdsUnsetWarning)
    assert len(unset) == sum(e.unset for e in od) == 67
    name = FAULHABER.name
    assert (
        f"{name} [2333sub3]: no DefaultValue; taken as unset (the drive's own value), held as 1 "
        "(its LowLimit)" in unset
    )
    assert f"{name} [1008]: no DefaultValue; taken as unset (the drive's own value), held as " \
        "'' (the empty string)" in unset
    assert od.read_bytes(0x1008) == b""  # VISIBLE_STRING without default

    assert (od.entry(0x6040).data_type, od.entry(0x6040).access) == (DataType.UNSIGNED16, "rww")
    assert (od.entry(0x6041).data_type, od.entry(0x6041).access) == (DataType.UNSIGNED16, "ro")
    assert od.entry(0x6041).unset and not od.entry(0x6040).unset
    assert od.get(0x6502) == 0x25 == PP | PV | HM
    mode = od.entry(0x6060)
    assert (mode.data_type, mode.access, mode.default, mode.low, mode.high) == (
        DataType.INTEGER8, "rww", 1, -9, 6)
    assert [od.get(0x608F, s) for s in (1, 2)] == [2048, 1]
    assert {od.entry(0x608F, s).access for s in (1, 2)} == {"ro"}
    assert {od.entry(i, s).access for i in (0x6091, 0x6092) for s in (1, 2)} == {"rw"}
    assert [od.get(0x1018, s) for s in (1, 2, 3)] == [327, 3150, 2] and od.entry(0x1018, 4).unset
    for absent in (0x6076, 0x6072, 0x60C2, 0x1006, 0x60A8, 0x60A9):
        assert absent not in od.objects

    for base in (0x1400, 0x1600, 0x1800, 0x1A00):
        assert pdo_objects(od, base) == [base + n for n in range(4)]
    assert [od.get(0x1400 + n, 2) for n in range(4)] == [255] * 4
    assert [od.get(0x1800 + n, 1) for n in range(4)] == [0x181, 0x281, 0x381, 0x481]
    assert mapping_of(od, 0x1603) == [(0x6040, 0, 16), (0x257A, 0, 32)]
    assert mapping_of(od, 0x1A03) == [(0x6064, 0, 32), (0x606C, 0, 32)]
    assert od.entry(0x1600, 0).high == 4 and sorted(od.objects[0x1600].subs) == [0, 1, 2, 3, 4]
    assert {e.access for e in od.objects[0x1A00].subs.values()} == {"rw"}


def test_yiyou_euservo_loads() -> None:
    od, caught = load(YIYOU)
    assert categories(caught) == {EdsUnsetWarning}
    assert len(texts(caught, EdsUnsetWarning)) == sum(e.unset for e in od) == 9
    assert (od.entry(0x6040).data_type, od.entry(0x6040).access) == (DataType.UNSIGNED16, "rw")
    assert (od.entry(0x6041).data_type, od.entry(0x6041).access) == (DataType.UNSIGNED16, "ro")
    assert od.get(0x6502) == 0x3CD == PP | PV | TQ | IP | CSP | CSV | CST
    assert not od.entry(0x6502).pdo_mappable
    assert (od.entry(0x60C2, 1).access, od.get(0x60C2, 1)) == ("rw", 1)
    assert (od.entry(0x60C2, 2).access, od.get(0x60C2, 2)) == ("ro", -3)
    limit = od.entry(0x6072)
    assert (limit.data_type, limit.default, limit.low, limit.high) == (DataType.INTEGER16, 1000,
                                                                       100, 1000)
    assert od.get(0x1018, 0) == 3 and all(od.entry(0x1018, s).unset for s in (1, 2, 3))
    for absent in (0x6076, 0x608F, 0x6092, 0x60A8, 0x60A9):
        assert absent not in od.objects

    for base in (0x1400, 0x1600, 0x1800, 0x1A00):
        assert pdo_objects(od, base) == [base + n for n in range(4)]
    assert mapping_of(od, 0x1600) == [(0x6040, 0, 16), (0x60FF, 0, 32), (0x6060, 0, 8)]
    assert mapping_of(od, 0x1A00) == [(0x6041, 0, 16), (0x6061, 0, 8), (0x6077, 0, 16)]
    assert mapping_of(od, 0x1A01) == [(0x6064, 0, 32), (0x606C, 0, 32)]
    assert mapping_of(od, 0x1603) == mapping_of(od, 0x1A02) == mapping_of(od, 0x1A03) == []
    assert od.get(0x1403, 1) == 0x80000501 and od.get(0x1802, 1) == 0xC0000381


@pytest.mark.parametrize("path", VENDOR_FILES, ids=lambda p: p.stem)
def test_vendor_files_agree_with_canopen(path: Path) -> None:
    import canopen

    od, _ = load(path)
    theirs = canopen.objectdictionary.import_od(str(path), 1)
    compared = 0
    for entry in od:
        var = theirs.get_variable(entry.index, entry.subindex)
        assert var is not None, entry.where()
        assert var.data_type == entry.data_type, entry.where()
        assert var.access_type == entry.access, entry.where()
        assert var.pdo_mappable == entry.pdo_mappable, entry.where()
        assert (var.min, var.max) == (entry.low, entry.high), entry.where()
        # canopen leaves a missing default as None: those are exactly the unset entries
        assert (var.default is None) == entry.unset, entry.where()
        if not entry.unset:
            assert var.default == entry.default, entry.where()
        compared += 1
    variables = sum(  # canopen adds the [DummyUsage] types 0x0001..0x0007 as objects
        1 if isinstance(obj, canopen.objectdictionary.ODVariable) else len(obj)
        for obj in theirs.values() if obj.index > 0x0007
    )
    assert compared == variables


def test_the_shipped_eds_loads_without_a_warning() -> None:
    import canopen

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        od = ObjectDictionary.from_eds(SERVO_DRIVE_EDS, node_id=1)
    assert not any(e.unset for e in od)
    theirs = canopen.objectdictionary.import_od(str(SERVO_DRIVE_EDS), 1)
    for entry in od:
        if entry.data_type in (DataType.REAL32, DataType.REAL64):
            continue  # canopen drops REAL limits
        var = theirs.get_variable(entry.index, entry.subindex)
        assert var is not None, entry.where()
        assert (var.min, var.max) == (entry.low, entry.high), entry.where()


# ------------------------------------------------------------------ synthetic files

HEADER = "[FileInfo]\nFileName=snippet.eds\nEDSVersion=4.0\n\n[DeviceInfo]\nVendorName=test\n\n"


def var(index: str, data_type: str, access: str = "rw", name: str | None = None,
        **keys: str) -> str:
    """One VAR section; ``keys`` become ``Key=value`` lines (DefaultValue, LowLimit, ...)."""
    lines = [f"[{index}]", f"ParameterName={name or 'Object ' + index}", "ObjectType=0x7",
             f"DataType={data_type}", f"AccessType={access}", "PDOMapping=0"]
    lines += [f"{key}={value}" for key, value in keys.items()]
    return "\n".join(lines) + "\n\n"


def sub(index: str, subindex: int, data_type: str, access: str = "rw",
        default: str | None = None) -> str:
    lines = [f"[{index}sub{subindex:X}]", f"ParameterName=Sub {subindex}", "ObjectType=0x7",
             f"DataType={data_type}", f"AccessType={access}", "PDOMapping=0"]
    if default is not None:
        lines.append(f"DefaultValue={default}")
    return "\n".join(lines) + "\n\n"


def record(index: str, subnumber: int) -> str:
    return f"[{index}]\nParameterName=Record {index}\nObjectType=0x9\nSubNumber={subnumber}\n\n"


def snippet(tmp_path: Path, *sections: str, data: bytes | None = None) -> Path:
    path = tmp_path / "snippet.eds"
    path.write_bytes(data if data is not None else (HEADER + "".join(sections)).encode("ascii"))
    return path


def test_a_missing_default_is_unset_and_holds_the_type_zero_or_the_nearest_limit(
        tmp_path: Path) -> None:
    path = snippet(
        tmp_path,
        var("2000", "0x0007"),
        var("2001", "0x0006", LowLimit="1", HighLimit="255"),  # the Technosoft [2006] case
        var("2002", "0x0003", LowLimit="-100", HighLimit="-10"),
        var("2003", "0x0004", LowLimit="-5", HighLimit="5"),
        var("2004", "0x0008", LowLimit="0.1", HighLimit="2.5"),
    )
    od, caught = load(path)
    assert categories(caught) == {EdsUnsetWarning}
    assert texts(caught, EdsUnsetWarning) == [
        ("snippet.eds [2000]: no DefaultValue; taken as unset (the drive's own value), held as 0 "
        "(the type's zero)"),
        ("snippet.eds [2001]: no DefaultValue; taken as unset (the drive's own value), held as 1 "
        "(its LowLimit)"),
        ("snippet.eds [2002]: no DefaultValue; taken as unset (the drive's own value), held as "
        "-10 (its HighLimit)"),
        ("snippet.eds [2003]: no DefaultValue; taken as unset (the drive's own value), held as 0 "
        "(the type's zero)"),
        ("snippet.eds [2004]: no DefaultValue; taken as unset (the drive's own value), held as "
        "0.10000000149011612 (its LowLimit)"),
    ]
    assert [od.get(i) for i in range(0x2000, 0x2004)] == [0, 1, -10, 0]
    assert all(e.unset for e in od)
    for entry in od:
        assert entry.check(entry.default) == entry.default  # the stand-in is a valid value
    real = od.entry(0x2004)
    assert isinstance(real.default, float) and real.low is not None
    assert real.default >= real.low  # REAL32-rounded upwards
    assert od.read_bytes(0x2001) == b"\x01\x00"
    od.write(0x2001, 0, 7)
    od.reset()
    assert od.get(0x2001) == 1  # reset restores the stand-in
    with pytest.raises(ValueRangeError):
        od.write(0x2001, 0, 0)  # the limits still apply to writes


def test_an_empty_default_is_unset_for_a_number_and_empty_for_a_string(tmp_path: Path) -> None:
    path = snippet(
        tmp_path,
        var("2000", "0x0006", DefaultValue=""),
        var("2001", "0x0009", DefaultValue=""),
        var("2002", "0x000A", DefaultValue=""),
    )
    od, caught = load(path)
    assert texts(caught, EdsUnsetWarning) == [
        ("snippet.eds [2000]: empty DefaultValue; taken as unset (the drive's own value), held as "
        "0 (the type's zero)")
    ]
    assert len(caught) == 1
    assert (od.get(0x2000), od.entry(0x2000).unset) == (0, True)
    assert (od.get(0x2001), od.entry(0x2001).unset) == ("", False)
    assert (od.get(0x2002), od.entry(0x2002).unset) == (b"", False)


@pytest.mark.parametrize(
    ("data_type", "empty", "held"),
    [
        ("0x000F", b"", "b'' (no bytes)"),  # DOMAIN
        ("0x000A", b"", "b'' (no bytes)"),  # OCTET_STRING
        ("0x0009", "", "'' (the empty string)"),  # VISIBLE_STRING
    ],
    ids=["DOMAIN", "OCTET_STRING", "VISIBLE_STRING"],
)
def test_strings_and_domains_without_a_default_are_empty_and_unset(
        tmp_path: Path, data_type: str, empty: str | bytes, held: str) -> None:
    od, caught = load(snippet(tmp_path, var("2000", data_type)))
    assert texts(caught, EdsUnsetWarning) == [
        (f"snippet.eds [2000]: no DefaultValue; taken as unset (the drive's own value), held as "
        f"{held}")
    ]
    entry = od.entry(0x2000)
    assert entry.unset and entry.default == entry.value == empty
    assert od.read_bytes(0x2000) == b""


def test_objecttype_domain_without_a_datatype_is_a_domain(tmp_path: Path) -> None:
    od, caught = load(snippet(
        tmp_path, "[2000]\nParameterName=Program download\nObjectType=0x2\nAccessType=wo\n\n"))
    entry = od.entry(0x2000)
    assert (entry.data_type, entry.access, entry.default, entry.unset) == (
        DataType.DOMAIN, "wo", b"", True)
    assert categories(caught) == {EdsUnsetWarning}


def test_integer8_hex_limits(tmp_path: Path) -> None:
    import canopen

    path = snippet(
        tmp_path,
        var("2000", "0x0002", LowLimit="0x80", HighLimit="0x7F", DefaultValue="0"),
        var("2001", "0x0002", LowLimit="0xFA", HighLimit="0xFD", DefaultValue="0xFD"),
        var("2002", "0x0002", LowLimit="0", HighLimit="0xFF", DefaultValue="8"),
        var("2003", "0x0002", HighLimit="0xFF", DefaultValue="1"),
        var("2004", "0x0002", HighLimit="0xFF"),
        var("2005", "0x0002", LowLimit="-128", HighLimit="127", DefaultValue="0x7F"),
    )
    od, caught = load(path)

    def limits(index: int) -> tuple[object, object]:
        return od.entry(index).low, od.entry(index).high

    # The two's-complement bit pattern of the type's width, as canopen reads it
    assert limits(0x2000) == (-128, 127)
    assert limits(0x2001) == (-6, -3) and od.get(0x2001) == -3
    assert od.get(0x2005) == 127
    theirs = canopen.objectdictionary.import_od(str(path), 1)
    for index in (0x2000, 0x2001, 0x2005):
        theirs_var = theirs.get_variable(index)
        assert theirs_var is not None
        assert (theirs_var.min, theirs_var.max) == limits(index)
    # ... unless that contradicts the object and the plain number does not: then the plain
    # number, capped at the INTEGER8 range
    assert limits(0x2002) == (0, 127) and od.get(0x2002) == 8
    assert limits(0x2003) == (None, 127) and od.get(0x2003) == 1
    assert texts(caught, EdsValueWarning) == [
        ("snippet.eds [2002]: HighLimit 0xFF read as the plain number 255, capped at 127 (the "
        "INTEGER8 maximum): as a two's-complement bit pattern it is -1, and then the LowLimit 0 "
        "is above the HighLimit -1"),
        ("snippet.eds [2003]: HighLimit 0xFF read as the plain number 255, capped at 127 (the "
        "INTEGER8 maximum): as a two's-complement bit pattern it is -1, and then the "
        "DefaultValue 1 is above the HighLimit -1"),
    ]
    od.write(0x2002, 0, 100)
    with pytest.raises(ValueRangeError):
        od.write(0x2002, 0, -1)
    # Nothing contradicts the bit pattern of a lone HighLimit=0xFF: -1, and the unset value -1
    assert limits(0x2004) == (None, -1)
    assert od.entry(0x2004).unset and od.get(0x2004) == -1


def test_limits_that_contradict_each_other_or_exceed_the_type(tmp_path: Path) -> None:
    path = snippet(
        tmp_path,
        var("2000", "0x0006", LowLimit="10", HighLimit="5", DefaultValue="7"),
        var("2001", "0x0005", HighLimit="300", DefaultValue="7"),
        var("2002", "0x0005", LowLimit="abc", DefaultValue="7"),
        var("2003", "0x0009", LowLimit="0", DefaultValue="text"),
    )
    od, caught = load(path)
    assert texts(caught, EdsValueWarning) == [
        ("snippet.eds [2000]: LowLimit 10 is above HighLimit 5; both ignored (the UNSIGNED16 "
        "range applies)"),
        "snippet.eds [2001]: HighLimit 300 is outside the UNSIGNED8 range 0..255; capped at 255",
        "snippet.eds [2002]: LowLimit 'abc' is not an integer; ignored",
        "snippet.eds [2003]: LowLimit on a VISIBLE_STRING object; ignored",
    ]
    assert [(od.entry(i).low, od.entry(i).high) for i in range(0x2000, 0x2004)] == [
        (None, None), (None, 255), (None, None), (None, None)]
    assert [od.get(i) for i in range(0x2000, 0x2004)] == [7, 7, 7, "text"]


def test_an_invalid_default_is_unset(tmp_path: Path) -> None:
    path = snippet(
        tmp_path,
        var("2000", "0x0006", LowLimit="1", HighLimit="100", DefaultValue="0"),
        var("2001", "0x0005", DefaultValue="0x1FF"),
        var("2002", "0x0007", DefaultValue="fast"),
        var("2003", "0x000A", DefaultValue="0x123"),
    )
    od, caught = load(path)
    assert texts(caught, EdsValueWarning) == [
        ("snippet.eds [2000]: DefaultValue 0 is invalid (0 is below the low limit 1); taken as "
        "unset (the drive's own value), held as 1 (its LowLimit)"),
        ("snippet.eds [2001]: DefaultValue 0x1FF is invalid (511 is outside the UNSIGNED8 range "
        "0..255); taken as unset (the drive's own value), held as 0 (the type's zero)"),
        ("snippet.eds [2002]: DefaultValue 'fast' is not an integer; taken as unset (the drive's "
        "own value), held as 0 (the type's zero)"),
        ("snippet.eds [2003]: DefaultValue '0x123' is not a hex byte string; taken as unset (the "
        "drive's own value), held as b'' (no bytes)"),
    ]
    assert all(e.unset for e in od)


def test_latin1_and_cp1252_files_load(tmp_path: Path) -> None:
    body = HEADER + var("2000", "0x0007", name="Vitesse réelle en µm/s", DefaultValue="1")
    body += var("2001", "0x0009", name="Firmware", DefaultValue="Version – 2 €")
    od, caught = load(snippet(tmp_path, data=body.encode("cp1252")))
    assert texts(caught, EdsEncodingWarning) == [
        "snippet.eds: not UTF-8 (byte 0xE9 on line 9); read as Windows-1252 (cp1252)"
    ]
    assert od.entry(0x2000).name == "Vitesse réelle en µm/s"
    # A VISIBLE_STRING carries single bytes: what Latin-1 lacks is replaced, and warned
    assert od.get(0x2001) == "Version ? 2 ?"
    assert any(t.startswith("snippet.eds [2001]: DefaultValue 'Version – 2 €'")
               for t in texts(caught, EdsValueWarning))

    latin1 = HEADER + var("2000", "0x0007", name="Drehzahl Ist-Wert (1/min) \xb0", DefaultValue="1")
    od, caught = load(snippet(tmp_path, data=latin1.encode("latin-1")))
    assert categories(caught) == {EdsEncodingWarning}
    assert od.entry(0x2000).name == "Drehzahl Ist-Wert (1/min) °"

    # The same text in UTF-8 (with a BOM, as Windows editors write it) needs no assumption
    od, caught = load(snippet(tmp_path, data=b"\xef\xbb\xbf" + body.encode("utf-8")))
    assert not [w for w in caught if issubclass(w.category, EdsEncodingWarning)]
    assert od.entry(0x2000).name == "Vitesse réelle en µm/s"


@pytest.mark.parametrize("node_id", [1, 5, 127])
def test_nodeid_in_defaults(tmp_path: Path, node_id: int) -> None:
    path = snippet(
        tmp_path,
        var("2000", "0x0007", DefaultValue="$NODEID+0x180"),
        var("2001", "0x0007", DefaultValue="0x200 + $NODEID"),
        var("2002", "0x0005", DefaultValue="$NODEID"),
        var("2003", "0x0007", DefaultValue="$nodeid+0x80000380"),
        var("2004", "0x0005", LowLimit="$NODEID", DefaultValue="$NODEID"),
    )
    od, caught = load(path, node_id=node_id)
    assert caught == []
    assert [od.get(i) for i in range(0x2000, 0x2005)] == [
        0x180 + node_id, 0x200 + node_id, node_id, 0x80000380 + node_id, node_id]
    assert od.entry(0x2004).low == node_id


def test_number_notations(tmp_path: Path) -> None:
    path = snippet(
        tmp_path,
        var("2000", "0x0007", DefaultValue="010"),  # CiA 306: a leading 0 is octal
        var("2001", "0x0007", DefaultValue="007"),  # octal and decimal agree: no warning
        var("2002", "0x0001", DefaultValue="TRUE"),
        var("2003", "0x0003", DefaultValue="-0x10"),
        var("2004", "0x0004", DefaultValue="0xFFFFFFFF"),
        "[2005]\nParameterName=Decimal codes\nObjectType=7\nDataType=7\nAccessType=RO\n"
        "DefaultValue=12\n\n",
        var("2006", "0x0005", access="r", DefaultValue="3"),
        var("2007", "0x0008", DefaultValue="0x3F800000"),
        var("2008", "0x0008", DefaultValue="0.1"),
    )
    od, caught = load(path)
    assert texts(caught, EdsValueWarning) == [
        "snippet.eds [2000]: DefaultValue '010' has a leading 0 and is read as octal 8, as in C",
        "snippet.eds [2006]: AccessType 'r' is not CiA 306; taken as 'ro'",
        ("snippet.eds [2007]: DefaultValue 0x3F800000 is read as the IEEE 754 bit pattern of the "
        "REAL32 1.0"),
    ]
    assert [od.get(i) for i in range(0x2000, 0x2008)] == [8, 7, 1, -16, -1, 12, 3, 1.0]
    assert od.entry(0x2005).access == od.entry(0x2006).access == "ro"
    assert od.get(0x2008) == pytest.approx(0.1)  # a plain REAL stays a plain number


def test_unusable_objects_are_left_out(tmp_path: Path) -> None:
    path = snippet(
        tmp_path,
        "[OptionalObjects]\nSupportedObjects=2\n1=0x2000\n2=0x2FFF\n\n",
        var("2000", "0x0010", DefaultValue="1"),  # INTEGER24: no codec here
        var("2001", "0x0040", DefaultValue="1"),
        var("2002", "0x0005", access="readonly", DefaultValue="1"),
        "[2003]\nParameterName=No type\nAccessType=rw\n\n",
        sub("2004", 1, "0x0005", default="1"),  # no [2004]
        var("2005", "0x0005", DefaultValue="3"),
        "[5FFF]\nObjectType=0x7\nDataType=0x0005\nAccessType=ro\nDefaultValue=1\n\n",
    )
    od, caught = load(path)
    assert texts(caught, EdsObjectWarning) == [
        ("snippet.eds [2000]: DataType 0x0010 (INTEGER24) has no codec in this object dictionary;"
        " object left out"),
        "snippet.eds [2001]: DataType 0x0040 is not a CiA 301 static data type; object left out",
        "snippet.eds [2002]: unknown AccessType 'readonly'; object left out",
        "snippet.eds [2003]: no DataType; object left out",
        "snippet.eds [5FFF]: no ParameterName; named '5FFF'",
        "snippet.eds [2004sub1]: there is no [2004] section; sub-object left out",
        ("snippet.eds [OptionalObjects]: 0x2FFF is listed but there is no [2FFF] section; it is "
        "not in the object dictionary"),
    ]
    assert sorted(od.objects) == [0x2005, 0x5FFF]
    assert od.get(0x2005) == 3 and od.entry(0x5FFF).name == "5FFF"


def test_layout_freedoms(tmp_path: Path) -> None:
    path = snippet(
        tmp_path,
        sub("2001", 1, "0x0005", default="3"),  # before its object
        record("2001", 2),
        sub("2001", 0, "0x0005", access="ro", default="1"),
        "[2002]\nPARAMETERNAME=Upper-case keys\ndatatype=0x0006\nAccessType=ro\n"
        "defaultvalue=0x1234\n\n",
        "[2003]\nParameterName=Outputs\nObjectType=0x8\nDataType=0x0006\nAccessType=rw\n"
        "DefaultValue=7\nPDOMapping=1\nCompactSubObj=3\n\n"
        "[2003Name]\nNrOfEntries=1\n2=Output B\n\n",
        "[0005]\nParameterName=UNSIGNED8\nObjectType=0x5\nDataType=0x0007\nAccessType=ro\n"
        "DefaultValue=8\n\n",
    )
    od, caught = load(path)
    assert caught == []
    assert [od.get(0x2001, s) for s in (0, 1)] == [1, 3]
    assert od.get(0x2002) == 0x1234 and od.entry(0x2002).name == "Upper-case keys"
    assert [e.name for e in od.objects[0x2003].subs.values()] == [
        "Number of entries", "Outputs1", "Output B", "Outputs3"]
    assert [od.get(0x2003, s) for s in range(4)] == [3, 7, 7, 7]
    assert od.entry(0x2003, 2).pdo_mappable and od.entry(0x2003, 0).access == "ro"
    assert 0x0005 not in od.objects  # a type definition holds no value


@pytest.mark.parametrize(
    ("body", "message"),
    [
        (var("2000", "0x0005") + var("2000", "0x0005"), r"section \[2000\] appears twice"),
        (var("2000", "0x0005", pdomapping="1"), r"\[2000\]: key pdomapping appears twice"),
        ("just text\n", "not an EDS file"),
        ("[Comments]\nLines=0\n", "no object sections"),
        (var("2000", "0x0005").replace("ObjectType=0x7", "ObjectType=0x3"),
         r"\[2000\]: ObjectType 0x3 is not a CiA 301 object code"),
        (var("2000", "0x0005").replace("ObjectType=0x7", "ObjectType=seven"),
         "ObjectType 'seven' is not a number"),
        (record("2000", 1) + sub("2000", 0x100, "0x0005"), "sub-index 0x100 is above 0xFF"),
        (var("2a00", "0x0005") + var("2A00", "0x0005"), r"\[2a00\] and \[2A00\] both define"),
    ],
    ids=["section-twice", "key-twice", "not-ini", "no-objects", "objecttype",
         "objecttype-text", "subindex", "index-twice"],
)
def test_a_broken_structure_is_an_eds_error(tmp_path: Path, body: str, message: str) -> None:
    with pytest.raises(EdsError, match=message) as err:
        load(snippet(tmp_path, body))
    assert "snippet.eds" in str(err.value)
    assert isinstance(err.value, DriversError)


# ------------------------------------------------------------------ PDO parameters

STATUSWORD = var("6041", "0x0006", access="ro", DefaultValue="0")
POSITION = var("6064", "0x0004", access="ro", DefaultValue="0")


def tpdo1(count: str, *entries: str | None, cob_id: str | None = "$NODEID+0x180",
          extra: str = "") -> str:
    """TPDO1: communication 0x1800 and mapping 0x1A00 with ``entries`` as sub-indices 1..n."""
    text = STATUSWORD + POSITION + extra
    text += record("1800", 3) + sub("1800", 0, "0x0005", "ro", "2")
    text += sub("1800", 1, "0x0007", "rw", cob_id) + sub("1800", 2, "0x0005", "rw", "1")
    text += record("1A00", len(entries) + 1) + sub("1A00", 0, "0x0005", "rw", count)
    for n, entry in enumerate(entries, 1):
        text += sub("1A00", n, "0x0007", "rw", entry)
    return text


def test_a_well_formed_pdo_loads(tmp_path: Path) -> None:
    od, caught = load(snippet(tmp_path, tpdo1("2", "0x60410010", "0x60640020", "0", None)))
    assert mapping_of(od, 0x1A00) == [(0x6041, 0, 16), (0x6064, 0, 32)]
    assert od.get(0x1800, 1) == 0x181
    # an unused entry may lack its default, as anywhere
    assert [t.split(":")[0] for t in texts(caught, EdsUnsetWarning)] == ["snippet.eds [1A00sub4]"]


def test_pdo_tolerances(tmp_path: Path) -> None:
    # A dummy entry (CiA 301: the index of a static type) and a COB-ID without default
    od, caught = load(snippet(tmp_path, tpdo1("2", "0x00050008", "0x60640020", cob_id=None)))
    assert mapping_of(od, 0x1A00) == [(0x0005, 0, 8), (0x6064, 0, 32)]
    assert od.entry(0x1800, 1).unset
    assert texts(caught, EdsUnsetWarning) == [
        ("snippet.eds [1800sub1]: no DefaultValue; taken as unset (the drive's own value), held "
        "as 0 (the type's zero)")
    ]
    # A mapped object that this dictionary leaves out is warned, not refused
    left_out = var("2000", "0x0016", DefaultValue="0")  # UNSIGNED24
    od, caught = load(snippet(tmp_path, tpdo1("1", "0x20000018", extra=left_out)))
    assert texts(caught, EdsObjectWarning)[-1] == (
        "snippet.eds [1A00]: mapping entry 1 (0x20000018) maps 0x2000:00, which is left out")


@pytest.mark.parametrize(
    ("body", "message"),
    [
        (tpdo1("3", "0x60410010", "0x60640020"),
         r"\[1A00\]: sub-index 0 maps 3 objects by default, but mapping entry 3 is missing"),
        (tpdo1("2", "0x60410010", None),
         (r"\[1A00\]: sub-index 0 maps 2 objects by default, but mapping entry 2 has no "
         "DefaultValue")),
        (tpdo1("1", "0x60410020"),
         (r"mapping entry 1 \(0x60410020\) maps 0x6041:00 with 32 bits; it is a UNSIGNED16 of "
         "16 bits")),
        (tpdo1("1", "0x60420010"), r"maps 0x6042:00, which is not in the file"),
        (tpdo1("1", "0x60410000"), r"a length of 0 bits is not 1..64"),
        (tpdo1("3", "0x60640020", "0x60640020", "0x60410010"),
         r"the default mapping has 80 bits; a CAN frame carries 64"),
        (tpdo1("65", "0x60410010"), r"maps 65 objects by default; CiA 301 allows 64"),
        (tpdo1("1", "0x60410010", cob_id="0x181 plus node"),
         r"\[1800sub1\]: DefaultValue '0x181 plus node' is not an integer"),
        (tpdo1("1", "0x60410010").replace("[1A00sub1]\nParameterName=Sub 1\nObjectType=0x7\n"
                                          "DataType=0x0007", "[1A00sub1]\nParameterName=Sub 1\n"
                                          "ObjectType=0x7\nDataType=0x0010"),
         r"\[1A00sub1\]: DataType 0x0010 \(INTEGER24\) has no codec"),
        (STATUSWORD + var("1A00", "0x0007", DefaultValue="0"),
         r"\[1A00\]: a PDO mapping parameter must be an ARRAY or a RECORD, not ObjectType 0x7"),
        (record("1800", 2) + sub("1800", 0, "0x0005", "ro", "1")
         + sub("1800", 1, "0x0007", "rw", "0x181"),
         r"\[1800\]: no sub-index 2 \(transmission type\)"),
        (record("1800", 3) + sub("1800", 0, "0x0005", "ro", "2")
         + sub("1800", 1, "0x0006", "rw", "0x181") + sub("1800", 2, "0x0005", "rw", "1"),
         r"\[1800\]: sub-index 1 \(COB-ID\) is UNSIGNED16, not UNSIGNED32"),
        (sub("1A00", 0, "0x0005", "rw", "0"), r"\[1A00sub0\]: there is no \[1A00\] section"),
    ],
    ids=["count-above-entries", "active-entry-unset", "length", "object-missing", "zero-bits",
         "frame-overflow", "count-above-64", "cob-id", "entry-type", "mapping-var",
         "comm-without-sub2", "cob-id-type", "orphan"],
)
def test_a_malformed_pdo_is_an_eds_error(tmp_path: Path, body: str, message: str) -> None:
    with pytest.raises(EdsError, match=message):
        load(snippet(tmp_path, body))


def test_eds_warnings_are_drivers_errors_and_user_warnings() -> None:
    for category in (EdsUnsetWarning, EdsValueWarning, EdsObjectWarning, EdsEncodingWarning):
        assert issubclass(category, EdsWarning)
        assert issubclass(category, UserWarning) and issubclass(category, DriversError)
