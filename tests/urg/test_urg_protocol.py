"""SCIP 2.0 building blocks: encodings, check characters, commands, echoes, statuses, REP-117 ranges."""

from __future__ import annotations

import math

import numpy as np
import pytest

from headrig.drivers.urg import protocol as p
from headrig.errors import ProtocolError


def spec_vectors(fixtures):
    rows = []
    for line in (fixtures / "scip2_spec_encoding_vectors.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            rows.append(line.split("\t"))
    return rows


def test_spec_encoding_examples(fixtures):
    """The worked examples of the SCIP 2.0 spec (pp. 6-8): 1234 = 'CB', 5432 = '1Dh', 16,000,000 = 'm2@0'."""
    rows = spec_vectors(fixtures)
    kinds = {r[0] for r in rows}
    assert {"2char", "3char", "4char", "checksum"} <= kinds
    for kind, encoded, decoded in rows:
        if kind == "checksum":
            assert chr(p.check_char(encoded.encode())) == decoded, encoded
        else:
            width = int(kind[0])
            assert p.encode_value(int(decoded), width) == encoded.encode()
            assert p.decode_value(encoded) == int(decoded)


def test_encodings_limits_and_bad_characters():
    assert p.encode_value(4095, 2) == b"oo"
    assert p.encode_value(0, 3) == b"000"
    with pytest.raises(ValueError, match="does not fit"):
        p.encode_value(4096, 2)
    with pytest.raises(ValueError):
        p.encode_value(1, 5)
    with pytest.raises(ProtocolError, match="outside"):
        p.decode_value(b"0p0")  # 'p' = 0x70 is one past 'o'
    with pytest.raises(ProtocolError, match="whole number"):
        p.decode_values(b"0000", 3)
    values = np.array([0, 1, 19, 20, 4094, 5432, 262143])
    assert np.array_equal(p.decode_values(p.encode_values(values, 3), 3), values)
    with pytest.raises(ValueError, match="does not fit"):
        p.encode_values([262144], 3)


def test_commands_are_byte_exact():
    assert p.cmd_scan("MD", 44, 725, 1, 0, 0) == b"MD0044072501000\n"
    assert p.cmd_scan("GD", 44, 725, 1) == b"GD0044072501\n"
    assert p.cmd_scan("MS", 0, 768, 3, 9, 99) == b"MS0000076803999\n"
    assert p.cmd_tm(1) == b"TM1\n"
    assert p.cmd_scip2() == b"SCIP2.0\n"
    assert p.cmd_vv(tag="rig 1") == b"VV;rig 1\n"
    assert p.cmd_ss(115200) == b"SS115200\n"
    assert p.cmd_cr(0) == b"CR00\n"
    assert p.cmd_hs(True) == b"HS1\n"
    for cmd, text in ((p.cmd_pp, b"PP\n"), (p.cmd_ii, b"II\n"), (p.cmd_bm, b"BM\n"), (p.cmd_qt, b"QT\n"),
                      (p.cmd_rs, b"RS\n")):
        assert cmd() == text
    with pytest.raises(ValueError, match="at most 16"):
        p.cmd_vv(tag="x" * 17)
    with pytest.raises(ValueError, match="may hold"):
        p.cmd_vv(tag="a;b")
    with pytest.raises(ValueError, match="cluster"):
        p.ScanRequest("MD", 44, 725, 100)
    with pytest.raises(ValueError, match="TM control"):
        p.cmd_tm(3)


def test_scan_request_counts():
    r = p.ScanRequest("MD", 44, 725, 1)
    assert (r.n_values, r.width, r.streaming) == (682, 3, True)
    assert p.ScanRequest("GS", 44, 725, 3).n_values == math.ceil(682 / 3)
    assert p.ScanRequest("GD", 44, 725, 0).n_values == 682  # cluster 00 = no merging
    assert p.ScanRequest("MD", 10, 9).n_values == 0
    assert r.echo(remaining=7) == "MD0044072501007"


def test_parse_echo():
    e = p.parse_echo(b"MD0046060000000;abc")
    assert e.command == "MD" and e.tag == "abc" and e.scan is not None
    assert (e.scan.first_step, e.scan.last_step, e.scan.cluster, e.scan.skip, e.scan.count) == (46, 600, 0, 0, 0)
    assert p.parse_echo("GD0044072501").scan == p.ScanRequest("GD", 44, 725, 1)
    assert p.parse_echo("TM1").argument == "1"
    assert p.parse_echo("SCIP2.0").command == "SCIP2.0"
    assert p.parse_echo("XY12").command == ""
    assert p.parse_echo("MD00440725").command == ""  # too short for MD


@pytest.mark.parametrize(("command", "status", "words"), [
    ("SCIP2.0", "0E", "already in SCIP 2.0"),
    ("SCIP2.0", "0", "switched"),
    ("BM", "02", "already on"),
    ("BM", "01", "cannot be lit"),
    ("GD", "10", "laser is off"),
    ("GD", "55", "hardware"),
    ("MD", "55", "hardware"),
    ("MD", "21", "stopped to check"),
    ("MD", "98", "resumed"),
    ("MD", "99", "scan data"),
    ("MD", "04", "out of range"),
    ("MD", "07", "number of scans"),
    ("QT", "0I", "firmware-update"),
    ("VV", "0G", "longer than 16"),
    ("TM", "04", "not in time-adjust"),
    ("QT", "E", "SCIP 1.1"),
])
def test_status_meanings(command, status, words):
    assert words in p.status_meaning(command, status)


def test_hardware_fault_ranges():
    assert p.status_is_hardware_fault("MD", "50") and p.status_is_hardware_fault("MD", "97")
    assert not p.status_is_hardware_fault("MD", "98") and p.status_is_hardware_fault("GD", "98")
    assert not p.status_is_hardware_fault("VV", "55")


def test_field_lines_sum_excludes_the_separator(fixtures):
    """On KEY:value;S lines the check covers KEY:value, not ';' (checked on PP and II too, not only VV)."""
    for name in ("wiki_urg04lx_PP_reply.bin", "wiki_urg04lx_II_reply.bin", "wiki_urg04lx_fw3.1.00_VV_reply.bin"):
        raw = (fixtures / name).read_bytes()
        for line in raw.split(b"\n")[2:]:
            if line:
                assert p.check_char(line[:-2]) == line[-1], line
                assert p.check_char(line[:-1]) != line[-1] or line == b"", line
        reply = p.decode_reply(raw)
        assert reply.valid and reply.ok, reply.error
    # firmware that sums the ';' as well is tolerated, as urg_library does
    lenient = p.encode_fields_reply("VV", [("SERI", "H0614967")], include_separator_in_sum=True)
    assert p.decode_reply(lenient).valid
    # a wrong check is reported, but the fields are kept (identity replies are advisory)
    broken = lenient.replace(b";" + lenient.split(b";")[1][:1], b";!")
    reply = p.decode_reply(broken)
    assert not reply.valid and reply.fields == {"SERI": "H0614967"} and reply.checksum_errors == 1
    assert "check character" in (reply.error or "")


def test_data_block_lines_and_straddling_values():
    values = np.arange(682) * 7 + 20
    block = p.encode_data_block(p.encode_values(values, 3))
    lines = block.split(b"\n")[:-1]
    assert len(lines) == 32 and all(len(ln) == 65 for ln in lines[:-1]) and len(lines[-1]) == 63
    # 64 is not a multiple of 3: a value straddles the first line break
    assert (64 % 3) != 0
    req = p.ScanRequest("GD", 44, 725, 1)
    raw = p.encode_scan_reply(req, 123, values)
    assert len(raw) == 2134  # the size every real GD0044072501 capture has
    reply = p.decode_reply(raw)
    assert reply.valid and np.array_equal(reply.values, values) and reply.timestamp_ms == 123
    ms = p.encode_scan_reply(p.ScanRequest("MS", 44, 725, 1, 0, 3), 1, values, remaining=3)
    assert len(ms) == 1435  # 1364 payload bytes = 21 lines + 20


def test_timestamp_is_24_bit():
    req = p.ScanRequest("MD", 384, 384, 1)
    raw = p.encode_scan_reply(req, (1 << 24) + 5, [254], remaining=0)
    assert p.decode_reply(raw).timestamp_ms == 5
    assert p.decode_reply(p.encode_tm1_reply((1 << 24) - 1)).timestamp_ms == (1 << 24) - 1


def test_error_codes_become_rep117():
    values = np.array([0, 1, 2, 7, 19, 20, 4095, 5600])
    ranges, codes = p.ranges_from_values(values, 3)
    assert np.isposinf(ranges[0]) and np.isnan(ranges[1:5]).all()
    assert list(ranges[5:]) == [20.0, 4095.0, 5600.0]
    assert list(codes) == [0, 1, 2, 7, 19, 0, 0, 0]
    ranges2, _ = p.ranges_from_values(values, 2)
    assert np.isposinf(ranges2[6])  # 'oo' in MS means "4095 mm or more"
    assert np.array_equal(p.values_from_ranges(ranges, codes), values)
    assert "weak" in p.error_code_meaning(1) and p.error_code_meaning(11) == "other error"


def test_cluster_takes_the_smallest_valid_reading():
    steps = np.full(769, 1000)
    steps[44:47] = [900, 7, 950]   # an error code inside a group is excluded
    steps[47:50] = [7, 6, 19]      # a group of errors only keeps an error code
    out = p.cluster_values(steps, 44, 49, 3)
    assert list(out) == [900, 7]
    assert list(p.cluster_values(steps, 44, 48, 0)) == [900, 7, 950, 7, 6]
    assert len(p.cluster_values(steps, 44, 725, 4)) == p.ScanRequest("MD", 44, 725, 4).n_values


def test_laser_scan_geometry_and_time():
    geo = p.URG_04LX
    values = np.full(682, 1500)
    values[0] = 0
    values[1] = 7
    reply = p.decode_reply(p.encode_md_reply(values, 1000))
    scan = p.laser_scan_from_reply(reply, 10_000_000_000, "laser_horizontal", 5, geo)
    assert scan.frame_id == "laser_horizontal" and scan.seq == 5 and scan.device_time_ms == 1000
    assert math.isclose(math.degrees(scan.angle_min_rad), -119.53125)
    assert math.isclose(math.degrees(scan.angle_max_rad), (725 - 384) * 360 / 1024)
    assert math.isclose(scan.time_increment_s, 60 / 600 / 1024)
    assert scan.stamp_ns == 10_000_000_000 + round(44 * 1e8 / 1024)  # ranges[0] is step 44
    assert math.isclose(scan.scan_time_s, 0.1)
    assert np.isposinf(scan.ranges_mm[0]) and np.isnan(scan.ranges_mm[1]) and scan.error_codes[1] == 7
    assert (scan.range_min_mm, scan.range_max_mm) == (20.0, 5600.0)
    clustered = p.decode_reply(p.encode_md_reply(np.full(228, 900), 0, cluster=3))
    s3 = p.laser_scan_from_reply(clustered, 0, "l", 0, geo)
    assert math.isclose(s3.angle_increment_rad, 3 * geo.step_angle_rad)
    assert math.isclose(s3.angle_min_rad, geo.angle_rad(45))  # centre of steps 44..46
    assert math.isclose(s3.time_increment_s, 3 * 60 / 600 / 1024)
    with pytest.raises(ProtocolError, match="no valid scan"):
        p.laser_scan_from_reply(p.decode_reply(b"QT\n00P\n\n"), 0, "l")


def test_geometry_from_pp(fixtures):
    reply = p.decode_reply((fixtures / "wiki_urg04lx_PP_reply.bin").read_bytes())
    geo = p.Geometry.from_pp_fields(reply.fields)
    assert geo == p.URG_04LX
    assert math.isclose(geo.step_period_ns, 97656.25)
    fields = dict(reply.fields)
    del fields["AMAX"]
    with pytest.raises(ProtocolError, match="no AMAX"):
        p.Geometry.from_pp_fields(fields)
    assert p.decode_reply(p.encode_fields_reply("PP", geo.pp_fields(), "00")) .raw == \
        (fixtures / "wiki_urg04lx_PP_reply.bin").read_bytes()
