"""SCIP 2.0, the protocol of Hokuyo URG range finders: every command encoded, every reply decoded.

Pure: bytes in, values out, no I/O and no clocks. The facts (Hokuyo drawing C-42-03320B, "Communication
Protocol Specification For SCIP2.0 Standard") in brief:

* host → sensor: a 2-character code, fixed-width decimal parameters, optionally ``;`` and a tag of at most
  16 characters that the sensor echoes back, then LF;
* sensor → host: the **echo** line, a **status** line (2 characters + check character; SCIP 1.1 sends one
  character without check), data lines each ending in their own check character, and an empty line: a reply
  always ends in LF LF;
* **check character** = (sum of the line's bytes before it) & 0x3F + 0x30. On ``KEY:value;S`` lines (VV, PP,
  II) the sum covers ``KEY:value`` but not the ``;`` (some firmware includes it; both are accepted there);
* values are 2, 3 or 4 characters of 6 bits each (+0x30): ranges in 3 (MD/GD) or 2 (MS/GS, saturating at
  4095), the 24-bit millisecond timestamp in 4;
* a scan's payload is cut into **64-byte lines**, each with its check character, and a value may straddle a
  line break (drop the check characters, join, then decode);
* ranges below 20 are **error codes**, never distances (0 = nothing within range, 1-19 = weak reflection,
  neighbouring errors, …): :func:`ranges_from_values` turns them into REP-117 ``+inf`` / ``nan`` and keeps the
  codes.

:class:`Framer` cuts a byte stream into replies incrementally (pymodbus style: it returns how many bytes it
used, 0 = need more), resynchronises after junk, and marks a reply whose lines fail as invalid (never
half-used). :class:`StreamDecoder` wraps it with a buffer and counters.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from headrig.errors import ProtocolError

# --------------------------------------------------------------------------- constants

#: every encoded character is value + 0x30, so it lies in '0' (0x30) … 'o' (0x6F)
CHAR_OFFSET = 0x30
CHAR_MAX = 0x6F
#: payload characters per data line (each line adds its check character and LF)
LINE_PAYLOAD = 64
#: values below this are error codes, not ranges
ERROR_CODE_LIMIT = 20
#: the 2-character encoding saturates here (a range >= 4095 mm reads as 'oo')
TWO_CHAR_SATURATED = 4095
#: the URG's millisecond counter is 24 bits wide (wraps every 4 h 39 min 37 s)
TIMESTAMP_MODULUS = 1 << 24
#: longest tag the sensor echoes
MAX_TAG_LENGTH = 16
TAG_CHARS = re.compile(r"[A-Za-z0-9 ._+@]*\Z")
#: bound on one reply: a full MD over steps 0..768 is ~2.4 kB
MAX_REPLY_BYTES = 4096

SCAN_COMMANDS = ("GD", "GS", "MD", "MS")
IDENTITY_COMMANDS = ("VV", "PP", "II")

#: URG error codes (values < 20 where a range should be), from the SCIP 2.0 spec's MD/GD error table
ERROR_CODE_MEANINGS: dict[int, str] = {
    0: "no object within range (possibly an object at 22 m)",
    1: "reflection too weak",
    2: "reflection too weak",
    6: "other error",
    7: "neighbouring steps are errors",
    8: "intensity difference of the two waves",
    9: "the same step failed in the last two scans",
    18: "strong reflector",
    19: "step cannot be measured",
}


def error_code_meaning(code: int) -> str:
    """What a URG error code (a value below 20 in place of a range) means."""
    if not 0 <= code < ERROR_CODE_LIMIT:
        raise ValueError(f"URG error codes are 0..19, found {code}")
    return ERROR_CODE_MEANINGS.get(code, "other error")


# --------------------------------------------------------------------------- check character and encodings


def check_char(data: bytes | bytearray | memoryview) -> int:
    """The SCIP check character of ``data`` (the bytes of a line before its check character)."""
    return (sum(data) & 0x3F) + CHAR_OFFSET


def with_check(data: bytes) -> bytes:
    """``data`` followed by its check character."""
    return bytes(data) + bytes((check_char(data),))


def encode_value(value: int, width: int) -> bytes:
    """One value in the SCIP ``width``-character encoding (2: 12 bits, 3: 18 bits, 4: 24 bits)."""
    if width not in (2, 3, 4):
        raise ValueError(f"SCIP encodings are 2, 3 or 4 characters wide, found {width}")
    if not 0 <= value < (1 << (6 * width)):
        raise ValueError(f"{value} does not fit in {width} SCIP characters (max {(1 << (6 * width)) - 1})")
    return bytes(((value >> (6 * (width - 1 - i))) & 0x3F) + CHAR_OFFSET for i in range(width))


def decode_value(chars: bytes | str) -> int:
    """The value of a run of SCIP characters (any width); raises ProtocolError on a character out of range."""
    raw = chars.encode("ascii", "replace") if isinstance(chars, str) else bytes(chars)
    value = 0
    for c in raw:
        if not CHAR_OFFSET <= c <= CHAR_MAX:
            raise ProtocolError(f"SCIP character {chr(c)!r} (0x{c:02x}) is outside '0'..'o'")
        value = (value << 6) | (c - CHAR_OFFSET)
    return value


def encode_values(values: Sequence[int] | np.ndarray, width: int) -> bytes:
    """Many values in the ``width``-character encoding, joined (vectorised)."""
    if width not in (2, 3, 4):
        raise ValueError(f"SCIP encodings are 2, 3 or 4 characters wide, found {width}")
    v = np.asarray(values, dtype=np.int64).ravel()
    limit = 1 << (6 * width)
    if v.size and (int(v.min()) < 0 or int(v.max()) >= limit):
        bad = int(v.min()) if int(v.min()) < 0 else int(v.max())
        raise ValueError(f"{bad} does not fit in {width} SCIP characters (max {limit - 1})")
    shifts = 6 * np.arange(width - 1, -1, -1, dtype=np.int64)
    chars = ((v[:, None] >> shifts[None, :]) & 0x3F) + CHAR_OFFSET
    return chars.astype(np.uint8).tobytes()


def decode_values(payload: bytes | bytearray | memoryview, width: int) -> np.ndarray:
    """The values in a joined payload (check characters already removed), as int64.

    Raises :class:`ProtocolError` if the length is not a multiple of ``width`` or a character is outside
    ``'0'..'o'``.
    """
    if width not in (2, 3, 4):
        raise ValueError(f"SCIP encodings are 2, 3 or 4 characters wide, found {width}")
    arr = np.frombuffer(payload, dtype=np.uint8)
    if arr.size % width:
        raise ProtocolError(f"payload of {arr.size} characters is not a whole number of {width}-character values")
    if arr.size and (int(arr.min()) < CHAR_OFFSET or int(arr.max()) > CHAR_MAX):
        pos = int(np.flatnonzero((arr < CHAR_OFFSET) | (arr > CHAR_MAX))[0])
        raise ProtocolError(f"payload character {chr(arr[pos])!r} (0x{arr[pos]:02x}) at {pos} is outside '0'..'o'")
    six = arr.reshape(-1, width).astype(np.int64) - CHAR_OFFSET
    out = six[:, 0].copy()
    for i in range(1, width):
        out = (out << 6) | six[:, i]
    return out


def encode_data_block(payload: bytes) -> bytes:
    """Cut a payload into 64-character lines, each followed by its check character and LF."""
    out = bytearray()
    for start in range(0, len(payload), LINE_PAYLOAD):
        chunk = payload[start:start + LINE_PAYLOAD]
        out += chunk
        out.append(check_char(chunk))
        out.append(0x0A)
    return bytes(out)


# --------------------------------------------------------------------------- commands


def _tagged(text: str, tag: str) -> str:
    if tag:
        if len(tag) > MAX_TAG_LENGTH:
            raise ValueError(f"SCIP tags are at most {MAX_TAG_LENGTH} characters, found {len(tag)}: {tag!r}")
        if not TAG_CHARS.match(tag):
            raise ValueError(f"SCIP tags may hold letters, digits, space, '.', '_', '+', '@'; found {tag!r}")
        return f"{text};{tag}"
    return text


def encode_command(code: str, parameters: str = "", tag: str = "") -> bytes:
    """Any command: ``code`` + fixed-width ``parameters`` (+ ``;tag``) + LF."""
    return (_tagged(code + parameters, tag) + "\n").encode("ascii")


@dataclass(frozen=True, slots=True)
class ScanRequest:
    """Parameters of GD/GS (one scan) and MD/MS (stream) requests, as sent or as echoed.

    ``cluster`` merges that many adjacent steps into one value (0 and 1 = none); ``skip`` ("scan interval",
    MD/MS only) drops that many scans between transmitted ones; ``count`` (MD/MS) is the number of scans
    asked for, 0 = until ``QT``; in a streamed data reply's echo it holds the scans still to come instead.
    """

    command: str = "MD"
    first_step: int = 44
    last_step: int = 725
    cluster: int = 1
    skip: int = 0
    count: int = 0
    tag: str = ""

    def __post_init__(self) -> None:
        if self.command not in SCAN_COMMANDS:
            raise ValueError(f"scan command must be one of {SCAN_COMMANDS}, found {self.command!r}")
        if not (0 <= self.first_step <= 9999 and 0 <= self.last_step <= 9999):
            raise ValueError(f"steps must be 0..9999, found {self.first_step}..{self.last_step}")
        if not 0 <= self.cluster <= 99:
            raise ValueError(f"cluster count must be 0..99, found {self.cluster}")
        if not 0 <= self.skip <= 9:
            raise ValueError(f"scan interval (skip) must be 0..9, found {self.skip}")
        if not 0 <= self.count <= 99:
            raise ValueError(f"number of scans must be 0..99, found {self.count}")

    @property
    def streaming(self) -> bool:
        return self.command[0] == "M"

    @property
    def width(self) -> int:
        """Characters per value: 2 for GS/MS, 3 for GD/MD."""
        return 2 if self.command[1] == "S" else 3

    @property
    def effective_cluster(self) -> int:
        return max(1, self.cluster)

    @property
    def n_values(self) -> int:
        """Values in one scan: ceil((last - first + 1) / cluster), 0 if last < first."""
        span = self.last_step - self.first_step + 1
        return max(0, math.ceil(span / self.effective_cluster))

    def echo(self, remaining: int | None = None) -> str:
        """The echo line; for a streamed data reply ``remaining`` replaces the requested count."""
        text = f"{self.command}{self.first_step:04d}{self.last_step:04d}{self.cluster:02d}"
        if self.streaming:
            n = self.count if remaining is None else remaining
            text += f"{self.skip:01d}{n:02d}"
        return _tagged(text, self.tag)

    def encode(self) -> bytes:
        """The command bytes to send."""
        return (self.echo() + "\n").encode("ascii")

    def same_scan_as(self, other: ScanRequest) -> bool:
        """Same command, steps, cluster and skip (the echo's count may differ)."""
        return (self.command, self.first_step, self.last_step, self.effective_cluster, self.skip) == (
            other.command, other.first_step, other.last_step, other.effective_cluster, other.skip)


def cmd_scip2(tag: str = "") -> bytes:
    """Switch a SCIP 1.1 sensor to SCIP 2.0 (does not survive a power cycle)."""
    return encode_command("SCIP2.0", tag=tag)


def cmd_vv(tag: str = "") -> bytes:
    """Version: VEND, PROD, FIRM, PROT, SERI."""
    return encode_command("VV", tag=tag)


def cmd_pp(tag: str = "") -> bytes:
    """Parameters: MODL, DMIN, DMAX, ARES, AMIN, AMAX, AFRT, SCAN."""
    return encode_command("PP", tag=tag)


def cmd_ii(tag: str = "") -> bytes:
    """Status: MODL, LASR, SCSP, MESM, SBPS, TIME, STAT."""
    return encode_command("II", tag=tag)


def cmd_bm(tag: str = "") -> bytes:
    """Laser on."""
    return encode_command("BM", tag=tag)


def cmd_qt(tag: str = "") -> bytes:
    """Laser off; stops any MD/MS stream."""
    return encode_command("QT", tag=tag)


def cmd_rs(tag: str = "") -> bytes:
    """Reset settings (motor speed, bit rate) and stop measuring."""
    return encode_command("RS", tag=tag)


def cmd_tm(mode: int, tag: str = "") -> bytes:
    """TM0 enter time-adjust mode, TM1 read the clock, TM2 leave."""
    if mode not in (0, 1, 2):
        raise ValueError(f"TM control code must be 0, 1 or 2, found {mode}")
    return encode_command("TM", str(mode), tag)


def cmd_ss(bit_rate: int, tag: str = "") -> bytes:
    """RS-232 bit rate (irrelevant over USB-CDC)."""
    if not 0 < bit_rate <= 999999:
        raise ValueError(f"bit rate must be 1..999999, found {bit_rate}")
    return encode_command("SS", f"{bit_rate:06d}", tag)


def cmd_cr(speed: int, tag: str = "") -> bytes:
    """Motor speed level (00 = default, 99 = reset)."""
    if not 0 <= speed <= 99:
        raise ValueError(f"motor speed code must be 0..99, found {speed}")
    return encode_command("CR", f"{speed:02d}", tag)


def cmd_hs(on: bool, tag: str = "") -> bytes:
    """High-sensitivity mode on/off (URG-04LX firmware 3.2.00 or later)."""
    return encode_command("HS", "1" if on else "0", tag)


def cmd_scan(command: str = "MD", first_step: int = 44, last_step: int = 725, cluster: int = 1,
             skip: int = 0, count: int = 0, tag: str = "") -> bytes:
    """GD/GS/MD/MS bytes (see :class:`ScanRequest`)."""
    return ScanRequest(command, first_step, last_step, cluster, skip, count, tag).encode()


# --------------------------------------------------------------------------- echo lines

_TAG_RE = rb"(?:;(?P<tag>[A-Za-z0-9 ._+@]{0,16}))?"
_CMD_RE = (rb"(?P<cmd>M[DS]\d{13}|G[DS]\d{10}|SCIP2\.0|VV|PP|II|BM|QT|RS|TM\d|SS\d{6}|CR\d{2}|HS\d|DB\d{2}"
           rb"|V|L[01])")
#: a known command at the end of a line (leftmost start): finds the echo behind junk glued to it
_ECHO_SUFFIX = re.compile(_CMD_RE + _TAG_RE + rb"\Z")
_ECHO_FULL = re.compile(_CMD_RE + _TAG_RE)
#: longest legitimate echo: MDxxxxxxxxxxxxx;<16>
MAX_ECHO_LENGTH = 32


@dataclass(frozen=True, slots=True)
class Echo:
    """A parsed echo line. ``command`` is the 2-letter code (``SCIP2.0``, ``V``… for those), or ``""`` for a
    command this module does not know; ``argument`` is the rest (``"1"`` for TM1); ``scan`` the parsed
    parameters of GD/GS/MD/MS."""

    text: str
    command: str
    argument: str = ""
    tag: str = ""
    scan: ScanRequest | None = None


def parse_echo(line: bytes | str) -> Echo:
    """Parse an echo line (without junk); unknown commands give ``command == ""``."""
    raw = line.encode("latin-1") if isinstance(line, str) else bytes(line)
    text = raw.decode("latin-1")
    m = _ECHO_FULL.fullmatch(raw)
    if m is None:
        return Echo(text, "")
    cmd = m.group("cmd").decode("ascii")
    tag = (m.group("tag") or b"").decode("ascii")
    if cmd in ("SCIP2.0", "V"):
        return Echo(text, cmd, "", tag)
    code, arg = cmd[:2], cmd[2:]
    if code in SCAN_COMMANDS:
        scan = ScanRequest(code, int(arg[0:4]), int(arg[4:8]), int(arg[8:10]),
                           int(arg[10:11]) if code[0] == "M" else 0,
                           int(arg[11:13]) if code[0] == "M" else 0, tag)
        return Echo(text, code, arg, tag, scan)
    return Echo(text, code, arg, tag)


# --------------------------------------------------------------------------- statuses

_SYNTAX_STATUSES = {
    "0A": "the sensor could not build the reply",
    "0B": "buffer shortage or duplicate command",
    "0C": "too few parameters",
    "0D": "undefined command",
    "0E": "undefined command",
    "0F": "too few parameters",
    "0G": "tag longer than 16 characters",
    "0H": "invalid character in the tag",
    "0I": "firmware-update mode (only VV, II, RS and SCIP2.0 work)",
    "0L": "abnormal state",
    "0M": "unstable state",
}
_SCAN_PARAM_STATUSES = {
    "01": "starting step is not a number",
    "02": "end step is not a number",
    "03": "cluster count is not a number",
    "04": "end step is out of range",
    "05": "end step is smaller than the starting step",
    "06": "scan interval is not a number",
    "07": "number of scans is not a number",
}
_COMMAND_STATUSES: dict[str, dict[str, str]] = {
    "BM": {"01": "the laser cannot be lit (malfunction or unstable)", "02": "the laser is already on"},
    "TM": {"01": "invalid TM control code", "02": "already in time-adjust mode",
           "03": "already out of time-adjust mode", "04": "TM1 sent while not in time-adjust mode"},
    "SS": {"01": "bit rate is not a number", "02": "invalid bit rate", "03": "already at that bit rate",
           "04": "bit rate change not supported"},
    "CR": {"01": "motor speed is not a number", "02": "motor speed out of range",
           "03": "already at that motor speed", "04": "motor speed change not supported"},
    "HS": {"01": "invalid parameter", "02": "already in that sensitivity mode",
           "03": "not supported by this firmware"},
}


def status_meaning(command: str, status: str) -> str:
    """A sentence for a reply status, e.g. ``status_meaning("GD", "10") == "the laser is off (send BM)"``."""
    if len(status) == 1:
        if command == "SCIP2.0":
            return "switched to SCIP 2.0" if status == "0" else f"SCIP 1.1 error {status!r}"
        return "accepted (SCIP 1.1)" if status == "0" else f"rejected by a SCIP 1.1 sensor (status {status!r})"
    if status == "00":
        return "accepted"
    if status == "99" and command in ("MD", "MS"):
        return "scan data follows"
    if command == "SCIP2.0" and status == "0E":
        return "already in SCIP 2.0 (SCIP2.0 is undefined there)"
    if status in _SYNTAX_STATUSES:
        return _SYNTAX_STATUSES[status]
    if command in SCAN_COMMANDS:
        if status in _SCAN_PARAM_STATUSES and (command[0] == "M" or status < "06"):
            return _SCAN_PARAM_STATUSES[status]
        if status == "10" and command[0] == "G":
            return "the laser is off (send BM first)"
        if status.isdigit():
            n = int(status)
            if command[0] == "M":
                if 21 <= n <= 49:
                    return "processing stopped to check an error"
                if 50 <= n <= 97:
                    return "hardware trouble (laser, motor…)"
                if n == 98:
                    return "resumed after the laser checked out normal"
            elif 50 <= n <= 98:
                return "hardware trouble (laser, motor…)"
    table = _COMMAND_STATUSES.get(command, {})
    if status in table:
        return table[status]
    return f"status {status}"


def status_is_ok(command: str, status: str) -> bool:
    """Whether a status is the normal answer (``00``, ``99`` in streams, ``0`` from SCIP 1.1 SCIP2.0)."""
    if command in ("MD", "MS") and status == "99":
        return True
    return status in ("00", "0")


def status_is_hardware_fault(command: str, status: str) -> bool:
    """Statuses 50-97 (MD/MS) and 50-98 (GD/GS) mean laser or motor trouble."""
    if command not in SCAN_COMMANDS or not status.isdigit() or len(status) != 2:
        return False
    n = int(status)
    return 50 <= n <= (97 if command[0] == "M" else 98)


# --------------------------------------------------------------------------- replies


@dataclass(frozen=True, slots=True, eq=False)
class Reply:
    """One framed reply.

    ``valid``: every line with a check character passed it, the structure is complete and the value count
    matches the request. ``error`` says why not (or what a non-normal status means). ``values`` holds the
    decoded integers (error codes included) only when valid. ``fields`` holds the ``KEY: value`` pairs of
    VV/PP/II (kept even when a line's check fails: identity replies are advisory).
    """

    raw: bytes
    echo: Echo
    status: str
    valid: bool
    error: str | None = None
    timestamp_ms: int | None = None
    values: np.ndarray | None = None
    fields: dict[str, str] | None = None
    checksum_errors: int = 0
    bad_data_lines: tuple[int, ...] = ()
    terminated: bool = True

    @property
    def command(self) -> str:
        return self.echo.command

    @property
    def scan(self) -> ScanRequest | None:
        return self.echo.scan

    @property
    def scip1(self) -> bool:
        """The status had one character: the sensor speaks SCIP 1.1."""
        return len(self.status) == 1

    @property
    def ok(self) -> bool:
        """Valid and the status is the normal one."""
        return self.valid and status_is_ok(self.command, self.status)

    @property
    def has_scan_data(self) -> bool:
        return self.values is not None and self.scan is not None

    def to_json_dict(self) -> dict[str, object]:
        """The ``headrig decode urg --json`` record for this reply."""
        scan = self.scan
        out: dict[str, object] = {
            "echo": self.echo.text,
            "command": self.command or None,
            "status": self.status,
            "status_meaning": status_meaning(self.command, self.status) if self.status else None,
            "valid": self.valid,
            "error": self.error,
            "timestamp_ms": self.timestamp_ms,
            "first_step": scan.first_step if scan else None,
            "last_step": scan.last_step if scan else None,
            "cluster": scan.effective_cluster if scan else None,
            "skip": scan.skip if scan and scan.streaming else None,
            "remaining_scans": scan.count if scan and scan.streaming and self.status == "99" else None,
            "encoding_chars": scan.width if scan else None,
            "ranges_mm": self.values.tolist() if self.values is not None else None,
            "checksum_errors": self.checksum_errors,
            "bad_data_lines": list(self.bad_data_lines),
            "terminated": self.terminated,
            "bytes": len(self.raw),
        }
        if self.fields is not None:
            out["fields"] = dict(self.fields)
        return out


def _line_check_ok(line: bytes) -> bool:
    return len(line) >= 2 and check_char(line[:-1]) == line[-1]


def _status_of(line: bytes) -> tuple[str, bool] | None:
    """(status, check ok) of a status line, or None if it cannot be one."""
    if len(line) == 3:
        return line[:2].decode("latin-1"), check_char(line[:2]) == line[2]
    if len(line) == 1:
        return line.decode("latin-1"), True
    return None


def _parse_field_line(line: bytes, checked: bool) -> tuple[str, str, bool] | None:
    """``KEY:value;S`` → (key, value, check ok); SCIP 1.1 lines have no ``;S``."""
    if checked:
        if len(line) < 3 or line[-2] != 0x3B:  # ';'
            return None
        body = line[:-2]
        ok = check_char(body) == line[-1] or check_char(line[:-1]) == line[-1]
    else:
        body, ok = line, True
    key, sep, value = body.partition(b":")
    if not sep:
        return None
    return key.decode("latin-1"), value.decode("latin-1"), ok


def decode_reply(raw: bytes, terminated: bool = True) -> Reply:
    """Decode one reply: the bytes from its echo up to and including the empty line (LF LF).

    ``terminated=False`` marks a reply whose end was not seen (the stream ended, or the next reply began
    without the empty line); it is still valid if everything it needs is there and checks out.
    """
    raw = bytes(raw)
    body = raw
    while body.endswith(b"\n"):
        body = body[:-1]
    lines = body.split(b"\n")
    if b"\r" in body:  # tolerate CR LF line ends
        lines = [ln[:-1] if ln.endswith(b"\r") else ln for ln in lines]
    echo = parse_echo(lines[0])
    where = f"URG reply to {echo.text!r}"
    if len(lines) < 2:
        return Reply(raw, echo, "", False, f"{where}: no status line", terminated=terminated)
    status_info = _status_of(lines[1])
    if status_info is None:
        return Reply(raw, echo, "", False, f"{where}: status line {lines[1][:16]!r} is neither 'SS'+check nor "
                     "one SCIP 1.1 character", terminated=terminated)
    status, status_ok = status_info
    if not status_ok:
        return Reply(raw, echo, status, False,
                     f"{where}: status line checksum {chr(lines[1][2])!r} != computed "
                     f"{chr(check_char(lines[1][:2]))!r}", checksum_errors=1, terminated=terminated)
    rest = lines[2:]
    cmd = echo.command
    scip1 = len(status) == 1
    scan = echo.scan
    if scan is not None and not scip1 and (
            (scan.streaming and status == "99") or (not scan.streaming and status == "00")):
        return _decode_scan(raw, echo, status, rest, terminated)
    if cmd in IDENTITY_COMMANDS or (cmd == "V" and scip1):
        return _decode_fields(raw, echo, status, rest, terminated, checked=not scip1)
    if cmd == "TM" and echo.argument == "1" and status == "00":
        if len(rest) != 1:
            return Reply(raw, echo, status, False, f"{where}: expected one time line, found {len(rest)} lines",
                         terminated=terminated)
        line = rest[0]
        if len(line) != 5:
            return Reply(raw, echo, status, False, f"{where}: time line {line!r} should be 4 characters and a "
                         "check character", terminated=terminated)
        if not _line_check_ok(line):
            return Reply(raw, echo, status, False, f"{where}: time line checksum {chr(line[4])!r} != computed "
                         f"{chr(check_char(line[:4]))!r}", checksum_errors=1, terminated=terminated)
        try:
            ts = decode_value(line[:4])
        except ProtocolError as exc:
            return Reply(raw, echo, status, False, f"{where}: {exc}", terminated=terminated)
        return Reply(raw, echo, status, True, None, timestamp_ms=ts, terminated=terminated)
    if not cmd and rest and not scip1:
        return Reply(raw, echo, status, False, f"{where}: echo line is no command this decoder knows (a byte "
                     f"lost?), followed by {len(rest)} lines", terminated=terminated)
    # any other reply: no body expected; lines that are there must pass their check (SCIP 2.0)
    bad = 0 if scip1 else sum(1 for ln in rest if not _line_check_ok(ln))
    if bad:
        return Reply(raw, echo, status, False, f"{where}: {bad} of {len(rest)} extra lines fail their check "
                     "character", checksum_errors=bad, terminated=terminated)
    error = None if status_is_ok(cmd, status) else f"sensor reports status {status}: {status_meaning(cmd, status)}"
    return Reply(raw, echo, status, True, error, terminated=terminated)


def _decode_fields(raw: bytes, echo: Echo, status: str, rest: list[bytes], terminated: bool,
                   checked: bool) -> Reply:
    where = f"URG reply to {echo.text!r}"
    fields: dict[str, str] = {}
    bad_lines: list[int] = []
    malformed: list[int] = []
    for i, line in enumerate(rest):
        parsed = _parse_field_line(line, checked)
        if parsed is None:
            malformed.append(i)
            continue
        key, value, ok = parsed
        fields[key] = value
        if not ok:
            bad_lines.append(i)
    error = None
    if bad_lines:
        first = rest[bad_lines[0]]
        error = (f"{where}: {len(bad_lines)} field line(s) fail their check character (first: "
                 f"{first[:-2].decode('latin-1')!r} has {chr(first[-1])!r}, computed "
                 f"{chr(check_char(first[:-2]))!r})")
    elif malformed:
        error = f"{where}: line {rest[malformed[0]][:24]!r} is not KEY:value;check"
    elif not status_is_ok(echo.command, status):
        error = f"sensor reports status {status}: {status_meaning(echo.command, status)}"
    return Reply(raw, echo, status, not bad_lines and not malformed, error, fields=fields,
                 checksum_errors=len(bad_lines), bad_data_lines=tuple(bad_lines), terminated=terminated)


_LINE = LINE_PAYLOAD + 2  # payload, check character, LF


def _fast_scan_values(raw: bytes, n_lines: int, scan: ScanRequest) -> np.ndarray | None:
    """The values of a well-formed scan reply, checked in one vectorised pass; None if anything is off
    (then the line-by-line path finds and reports it)."""
    expected = scan.n_values * scan.width
    full, tail = divmod(expected, LINE_PAYLOAD)
    if expected == 0 or n_lines != full + (1 if tail else 0):
        return None
    start = raw.find(b"\n", raw.find(b"\n", raw.find(b"\n") + 1) + 1) + 1
    size = full * _LINE + (tail + 2 if tail else 0)
    if start <= 0 or len(raw) < start + size:
        return None
    arr = np.frombuffer(raw, dtype=np.uint8, count=size, offset=start)
    block = arr[:full * _LINE].reshape(full, _LINE)
    if full and (not (block[:, -1] == 0x0A).all() or not (
            ((block[:, :LINE_PAYLOAD].sum(axis=1, dtype=np.int64) & 0x3F) + CHAR_OFFSET) == block[:, LINE_PAYLOAD]
    ).all()):
        return None
    payload = block[:, :LINE_PAYLOAD].ravel()
    if tail:
        last = arr[full * _LINE:]
        if last[-1] != 0x0A or (int(last[:tail].sum()) & 0x3F) + CHAR_OFFSET != last[tail]:
            return None
        payload = np.concatenate((payload, last[:tail]))
    # one pass for the range check: (c - 0x30) as uint8 wraps below '0', so > 0x3F catches both ends
    six = payload - np.uint8(CHAR_OFFSET)
    if int(six.max()) > 0x3F:
        return None
    six = six.reshape(-1, scan.width).astype(np.int64)
    if scan.width == 3:
        return (six[:, 0] << 12) | (six[:, 1] << 6) | six[:, 2]
    return (six[:, 0] << 6) | six[:, 1]


def _decode_scan(raw: bytes, echo: Echo, status: str, rest: list[bytes], terminated: bool) -> Reply:
    scan = echo.scan
    assert scan is not None
    where = f"URG reply to {echo.text!r}"
    if not rest:
        return Reply(raw, echo, status, False, f"{where}: no timestamp line", terminated=terminated)
    ts_line = rest[0]
    if len(ts_line) != 5:
        return Reply(raw, echo, status, False, f"{where}: timestamp line {ts_line.decode('latin-1')!r} has "
                     f"{max(len(ts_line) - 1, 0)} characters and a check character, expected 4",
                     terminated=terminated)
    if not _line_check_ok(ts_line):
        return Reply(raw, echo, status, False, f"{where}: timestamp line checksum {chr(ts_line[4])!r} != "
                     f"computed {chr(check_char(ts_line[:4]))!r}", checksum_errors=1, terminated=terminated)
    try:
        timestamp = decode_value(ts_line[:4])
    except ProtocolError as exc:
        return Reply(raw, echo, status, False, f"{where}: timestamp: {exc}", terminated=terminated)
    data_lines = rest[1:]
    fast = _fast_scan_values(raw, len(data_lines), scan)
    if fast is not None:
        return Reply(raw, echo, status, True, None, timestamp_ms=timestamp, values=fast, terminated=terminated)
    # the slow path says exactly what is wrong
    bad: list[int] = []
    short: list[int] = []
    last = len(data_lines) - 1
    for i, line in enumerate(data_lines):
        n = len(line)
        if n < 2 or (sum(line[:-1]) & 0x3F) + CHAR_OFFSET != line[-1]:
            bad.append(i)
        if (n != LINE_PAYLOAD + 1 and i != last) or n > LINE_PAYLOAD + 1:
            short.append(i)
    if bad:
        first = data_lines[bad[0]]
        detail = (f"check {chr(first[-1])!r} != computed {chr(check_char(first[:-1]))!r}" if len(first) >= 2
                  else "line too short")
        listed = ", ".join(map(str, bad[:8])) + (", …" if len(bad) > 8 else "")
        return Reply(raw, echo, status, False,
                     f"{where}: {len(bad)} of {len(data_lines)} data lines fail their check character "
                     f"(data lines {listed}; line {bad[0]}: {detail})",
                     timestamp_ms=timestamp, checksum_errors=len(bad), bad_data_lines=tuple(bad),
                     terminated=terminated)
    if short:
        return Reply(raw, echo, status, False,
                     f"{where}: data line {short[0]} has {len(data_lines[short[0]]) - 1} characters, expected "
                     f"{LINE_PAYLOAD} (a byte was lost or a line break dropped)",
                     timestamp_ms=timestamp, terminated=terminated)
    payload = b"".join([ln[:-1] for ln in data_lines])
    expected = scan.n_values * scan.width
    if len(payload) != expected:
        return Reply(raw, echo, status, False,
                     f"{where}: {scan.n_values} values of {scan.width} characters expected (steps "
                     f"{scan.first_step}..{scan.last_step}, cluster {scan.effective_cluster}), found "
                     f"{len(payload)} characters", timestamp_ms=timestamp, terminated=terminated)
    try:
        values = decode_values(payload, scan.width)
    except ProtocolError as exc:
        return Reply(raw, echo, status, False, f"{where}: {exc}", timestamp_ms=timestamp, terminated=terminated)
    return Reply(raw, echo, status, True, None, timestamp_ms=timestamp, values=values, terminated=terminated)


def decode_unchecked_values(reply: Reply) -> np.ndarray | None:
    """Forensics only: the values of a scan reply ignoring check characters (None if the structure is
    broken). Never publish these; a reply that failed its checks may hold wrong numbers."""
    if reply.scan is None:
        return None
    lines = reply.raw.rstrip(b"\n").split(b"\n")[3:]
    payload = b"".join(ln[:-1] for ln in lines)
    if len(payload) != reply.scan.n_values * reply.scan.width:
        return None
    try:
        return decode_values(payload, reply.scan.width)
    except ProtocolError:
        return None


# --------------------------------------------------------------------------- reply encoders (twin, tests)


def encode_status(status: str) -> bytes:
    """A status line without LF: 2 characters + check (SCIP 2.0) or 1 character (SCIP 1.1)."""
    raw = status.encode("ascii")
    if len(raw) == 1:
        return raw
    if len(raw) != 2:
        raise ValueError(f"a status has 2 characters (SCIP 2.0) or 1 (SCIP 1.1), found {status!r}")
    return with_check(raw)


def encode_reply(echo: str, status: str, body: bytes = b"") -> bytes:
    """echo LF status LF body LF: ``body`` is complete lines (each ending in LF) or empty."""
    return echo.encode("latin-1") + b"\n" + encode_status(status) + b"\n" + body + b"\n"


def encode_fields_reply(echo: str, fields: Iterable[tuple[str, str]], status: str = "00",
                        include_separator_in_sum: bool = False) -> bytes:
    """A VV/PP/II reply: one ``KEY:value;S`` line per field. ``include_separator_in_sum`` imitates firmware
    that sums the ``;`` too."""
    body = bytearray()
    for key, value in fields:
        text = f"{key}:{value}".encode("latin-1")
        summed = text + b";" if include_separator_in_sum else text
        body += text + b";" + bytes((check_char(summed),)) + b"\n"
    return encode_reply(echo, status, bytes(body))


def encode_tm1_reply(timestamp_ms: int, tag: str = "") -> bytes:
    """``TM1`` answered with the sensor's 24-bit millisecond counter."""
    line = with_check(encode_value(timestamp_ms % TIMESTAMP_MODULUS, 4)) + b"\n"
    return encode_reply(_tagged("TM1", tag), "00", line)


def encode_scan_reply(request: ScanRequest, timestamp_ms: int, values: Sequence[int] | np.ndarray,
                      status: str | None = None, remaining: int | None = None) -> bytes:
    """A scan data reply: GD/GS with status 00, MD/MS with status 99 and ``remaining`` scans in the echo."""
    v = np.asarray(values)
    if v.size != request.n_values:
        raise ValueError(f"{request.echo()} carries {request.n_values} values, found {v.size}")
    if status is None:
        status = "99" if request.streaming else "00"
    if request.width == 2:
        v = np.minimum(v, TWO_CHAR_SATURATED)
    body = with_check(encode_value(timestamp_ms % TIMESTAMP_MODULUS, 4)) + b"\n"
    body += encode_data_block(encode_values(v, request.width))
    return encode_reply(request.echo(remaining), status, body)


def encode_md_ack(request: ScanRequest, status: str = "00") -> bytes:
    """The acknowledgement of an MD/MS (or the error reply, with another status)."""
    return encode_reply(request.echo(), status)


def encode_md_reply(values: Sequence[int] | np.ndarray, timestamp_ms: int, first_step: int = 44,
                    last_step: int = 725, cluster: int = 1, skip: int = 0, remaining: int = 0,
                    encoding: int = 3, tag: str = "") -> bytes:
    """One streamed MD (``encoding=3``) or MS (``encoding=2``) data reply, byte-exact, for a scan whose step
    0 happened at device time ``timestamp_ms`` (taken mod 2**24). ``values`` are the raw values (mm, or
    error codes < 20), one per cluster group from ``first_step`` to ``last_step``."""
    if encoding not in (2, 3):
        raise ValueError(f"MD uses 3-character and MS 2-character values, found encoding={encoding}")
    req = ScanRequest("MD" if encoding == 3 else "MS", first_step, last_step, cluster, skip, 0, tag)
    return encode_scan_reply(req, timestamp_ms, values, "99", remaining)


def cluster_values(step_values: np.ndarray, first_step: int, last_step: int, cluster: int) -> np.ndarray:
    """What the sensor sends for ``step_values`` (one raw value per step, index = step) with clustering:
    the smallest valid range of each group, or the group's first error code if none is valid."""
    seg = np.asarray(step_values, dtype=np.int64)[first_step:last_step + 1]
    c = max(1, cluster)
    if c == 1:
        return seg.copy()
    n = math.ceil(seg.size / c)
    pad = n * c - seg.size
    big = np.iinfo(np.int64).max
    padded = np.concatenate([seg, np.full(pad, big, dtype=np.int64)]).reshape(n, c)
    valid = np.where(padded >= ERROR_CODE_LIMIT, padded, big)
    best = valid.min(axis=1)
    first_code = padded[:, 0]
    return np.where(best == big, first_code, best)


# --------------------------------------------------------------------------- geometry and scans


@dataclass(frozen=True, slots=True)
class Geometry:
    """A sensor's geometry from its PP reply (URG-04LX defaults).

    ``ares`` steps per revolution; ``afrt`` the front step; ``amin``/``amax`` the measurable steps;
    ``scan_rpm`` the motor speed. Angle(step) = (step - afrt) * 2π / ares, counter-clockwise from the front
    seen from above.
    """

    model: str = "URG-04LX"
    dmin_mm: int = 20
    dmax_mm: int = 5600
    ares: int = 1024
    amin: int = 44
    amax: int = 725
    afrt: int = 384
    scan_rpm: int = 600

    @classmethod
    def from_pp_fields(cls, fields: dict[str, str]) -> Geometry:
        """Build from a PP reply's fields; raises ProtocolError naming a missing or non-numeric key."""
        def number(key: str) -> int:
            if key not in fields:
                raise ProtocolError(f"PP reply has no {key} line (found: {', '.join(sorted(fields)) or 'none'})")
            m = re.match(r"\s*(\d+)", fields[key])
            if m is None:
                raise ProtocolError(f"PP reply {key}:{fields[key]!r} is not a number")
            return int(m.group(1))

        geo = cls(fields.get("MODL", "unknown").split("(")[0].strip() or "unknown", number("DMIN"),
                  number("DMAX"), number("ARES"), number("AMIN"), number("AMAX"), number("AFRT"),
                  number("SCAN"))
        if geo.ares <= 0 or geo.scan_rpm <= 0 or not geo.amin <= geo.amax:
            raise ProtocolError(f"PP reply is inconsistent: ARES {geo.ares}, SCAN {geo.scan_rpm}, "
                                f"AMIN {geo.amin} > AMAX {geo.amax}?")
        return geo

    @property
    def step_angle_rad(self) -> float:
        return 2.0 * math.pi / self.ares

    @property
    def scan_period_ns(self) -> int:
        """One motor revolution."""
        return round(60e9 / self.scan_rpm)

    @property
    def step_period_ns(self) -> float:
        """Time between adjacent steps (97.65625 µs on a URG-04LX)."""
        return 60e9 / (self.scan_rpm * self.ares)

    def angle_rad(self, step: float) -> float:
        return (step - self.afrt) * self.step_angle_rad

    def pp_fields(self, modl: str | None = None) -> list[tuple[str, str]]:
        """The fields of a PP reply describing this geometry (for the twin)."""
        return [("MODL", modl or f"{self.model}(Hokuyo Automatic Co.,Ltd.)"), ("DMIN", str(self.dmin_mm)),
                ("DMAX", str(self.dmax_mm)), ("ARES", str(self.ares)), ("AMIN", str(self.amin)),
                ("AMAX", str(self.amax)), ("AFRT", str(self.afrt)), ("SCAN", str(self.scan_rpm))]


URG_04LX = Geometry()


def ranges_from_values(values: np.ndarray, width: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """REP-117 ranges (float32 mm) and error codes (uint8) from raw decoded values.

    Code 0 ("nothing within range") → ``+inf``; codes 1-19 → ``nan`` (erroneous: a weak or odd return could
    be a dark object close by, so it must not read as free space); a saturated 2-character value (4095) →
    ``+inf``. ``error_codes`` holds the code where a value was one and 0 elsewhere.
    """
    v = np.asarray(values)
    ranges = v.astype(np.float32)
    is_code = v < ERROR_CODE_LIMIT
    codes = np.where(is_code, v, 0).astype(np.uint8)
    ranges[is_code] = np.nan
    ranges[v == 0] = np.inf
    if width == 2:
        ranges[v >= TWO_CHAR_SATURATED] = np.inf
    return ranges, codes


def values_from_ranges(ranges_mm: np.ndarray, error_codes: np.ndarray | None) -> np.ndarray:
    """Inverse of :func:`ranges_from_values` for 3-character scans (tests, re-encoding a log)."""
    r = np.asarray(ranges_mm)
    codes = np.zeros(r.shape, dtype=np.int64) if error_codes is None else np.asarray(error_codes, np.int64)
    finite = np.isfinite(r)
    return np.where(finite, np.nan_to_num(r, nan=0.0, posinf=0.0).astype(np.int64), codes)


@dataclass(frozen=True, slots=True)
class ScanTiming:
    """Where a scan's values sit in angle and time relative to its step-0 instant."""

    angle_min_rad: float
    angle_increment_rad: float
    first_offset_ns: float
    time_increment_s: float
    scan_time_s: float
    range_min_mm: float
    range_max_mm: float


def scan_timing(request: ScanRequest, geometry: Geometry = URG_04LX) -> ScanTiming:
    """Angles and times of a scan's values: value *i* covers steps ``first + i*c … first + i*c + c - 1``
    and is placed at the group's centre, both in angle and in time."""
    c = request.effective_cluster
    centre = request.first_step + (c - 1) / 2.0
    step_s = geometry.step_period_ns / 1e9
    rmax = float(geometry.dmax_mm if request.width == 3 else min(geometry.dmax_mm, TWO_CHAR_SATURATED - 1))
    return ScanTiming(geometry.angle_rad(centre), c * geometry.step_angle_rad, centre * geometry.step_period_ns,
                      c * step_s, (request.skip + 1) * geometry.scan_period_ns / 1e9, float(geometry.dmin_mm),
                      rmax)


def laser_scan_from_reply(reply: Reply, step0_host_ns: int, frame_id: str, seq: int = 0,
                          geometry: Geometry = URG_04LX):
    """The :class:`~headrig.messages.LaserScan` for a valid scan reply.

    ``step0_host_ns`` is the host time of the scan's step 0 (the instant the sensor's timestamp refers to);
    ``stamp_ns`` becomes the time of ``ranges_mm[0]`` (step-0 time + first step × step time, the ROS
    convention), so ``stamp_ns + i * time_increment_s`` is the time of value *i*. ``device_time_ms`` keeps
    the raw 24-bit step-0 counter. The same function serves the live driver, the decoder CLI and the
    simulator, so all three produce identical scans from identical bytes.
    """
    from headrig.messages import LaserScan

    if not reply.valid or reply.values is None or reply.scan is None:
        raise ProtocolError(f"URG reply to {reply.echo.text!r} carries no valid scan: {reply.error}")
    timing = scan_timing(reply.scan, geometry)
    ranges, codes = ranges_from_values(reply.values, reply.scan.width)
    return LaserScan(
        stamp_ns=int(step0_host_ns + round(timing.first_offset_ns)),
        frame_id=frame_id,
        angle_min_rad=timing.angle_min_rad,
        angle_increment_rad=timing.angle_increment_rad,
        ranges_mm=ranges,
        range_min_mm=timing.range_min_mm,
        range_max_mm=timing.range_max_mm,
        time_increment_s=timing.time_increment_s,
        scan_time_s=timing.scan_time_s,
        seq=seq,
        device_time_ms=reply.timestamp_ms,
        error_codes=codes,
    )


# --------------------------------------------------------------------------- framing


@dataclass(slots=True)
class FramerCounters:
    """What a framer saw: replies, how many were invalid, junk skipped, replies cut short."""

    replies: int = 0
    invalid: int = 0
    checksum_errors: int = 0
    junk_bytes: int = 0
    junk_runs: int = 0
    unterminated: int = 0

    def as_dict(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.__slots__}


def _is_header(echo_line: bytes, status_line: bytes) -> bool:
    """Whether two lines can open a reply: a (known or short) echo and a status that checks out."""
    n = len(status_line)
    if n == 3:
        if check_char(status_line[:2]) != status_line[2]:
            return False
        return len(echo_line) <= MAX_ECHO_LENGTH or _ECHO_SUFFIX.search(echo_line) is not None
    if n == 1:
        # SCIP 1.1: no check character, so insist on a known command as the whole echo
        return status_line != b"\r" and _ECHO_FULL.fullmatch(echo_line) is not None
    return False


class Framer:
    """Cuts replies off the front of a byte buffer (pure; no buffer of its own).

    :meth:`next_reply` returns ``(consumed, reply)``: ``consumed == 0`` means more bytes are needed;
    ``reply is None`` with ``consumed > 0`` means junk was skipped (counted). A reply with any failing line
    comes back with ``valid=False`` (counted) and never with values.
    """

    def __init__(self, max_reply_bytes: int = MAX_REPLY_BYTES) -> None:
        self.max_reply_bytes = max_reply_bytes
        self.counters = FramerCounters()

    def _junk(self, n: int) -> tuple[int, None]:
        self.counters.junk_bytes += n
        self.counters.junk_runs += 1
        return n, None

    def next_reply(self, buf: bytes | bytearray, final: bool = False,
                   search_from: int = 0) -> tuple[int, Reply | None]:
        """Frame the next reply at the front of ``buf``. With ``final`` (end of stream) an unterminated
        remainder is decoded as a cut-off reply instead of waiting. ``search_from``: where to look for the
        terminator (bytes before it are known to hold none; an optimisation for incremental callers)."""
        n = len(buf)
        if n == 0:
            return 0, None
        if buf[0] == 0x0A:
            skip = 1
            while skip < n and buf[skip] == 0x0A:
                skip += 1
            return self._junk(skip)
        end = buf.find(b"\n\n", max(0, search_from - 1))
        if end < 0:
            if final:
                block, block_end, terminated = bytes(buf), n, False
                lines = block.split(b"\n")
                if lines[-1] == b"":
                    lines.pop()
            elif n > self.max_reply_bytes:
                cut = buf.find(b"\n", n - self.max_reply_bytes)
                return self._junk(cut + 1 if cut >= 0 else n - self.max_reply_bytes)
            else:
                return 0, None
        else:
            block_end, terminated = end + 2, True
            block = bytes(buf[:block_end])
            lines = block[:end].split(b"\n")
        header = -1
        for i in range(len(lines) - 1):
            if _is_header(lines[i], lines[i + 1]):
                header = i
                break
        if header < 0:
            return self._junk(block_end)
        if header > 0:
            return self._junk(sum(len(ln) + 1 for ln in lines[:header]))
        m = _ECHO_SUFFIX.search(lines[0])
        if m is not None and m.start() > 0:
            return self._junk(m.start())
        # a reply that lost its terminator runs into the next: cut at the next header
        lens = list(map(len, lines))
        for j in range(2, len(lines) - 1):
            if lens[j] <= MAX_ECHO_LENGTH and lens[j + 1] == 3:
                line = lines[j]
                if _ECHO_FULL.fullmatch(line) and _is_header(line, lines[j + 1]):
                    offset = sum(lens[:j]) + j
                    return self._emit(decode_reply(block[:offset], terminated=False), offset)
        return self._emit(decode_reply(block, terminated=terminated), block_end)

    def _emit(self, reply: Reply, consumed: int) -> tuple[int, Reply]:
        c = self.counters
        c.replies += 1
        if not reply.valid:
            c.invalid += 1
        c.checksum_errors += reply.checksum_errors
        if not reply.terminated:
            c.unterminated += 1
        return consumed, reply


class StreamDecoder:
    """A :class:`Framer` with its own buffer: :meth:`feed` bytes as they come, get complete replies."""

    def __init__(self, max_reply_bytes: int = MAX_REPLY_BYTES) -> None:
        self.framer = Framer(max_reply_bytes)
        self._buf = bytearray()
        self._searched = 0

    @property
    def counters(self) -> FramerCounters:
        return self.framer.counters

    @property
    def pending(self) -> int:
        """Bytes held waiting for the rest of a reply."""
        return len(self._buf)

    def feed(self, data: bytes | bytearray | memoryview) -> list[Reply]:
        """Add bytes; return every reply they complete, in order."""
        if data:
            self._buf += data
        return list(self._drain(final=False))

    def flush(self) -> list[Reply]:
        """End of stream: decode what is left as cut-off replies or junk."""
        out = list(self._drain(final=True))
        self._buf.clear()
        self._searched = 0
        return out

    def reset(self) -> None:
        """Forget buffered bytes (e.g. after reopening the port); counters stay."""
        self._buf.clear()
        self._searched = 0

    def _drain(self, final: bool) -> Iterator[Reply]:
        buf = self._buf
        pos = 0
        framer = self.framer
        while pos < len(buf):
            view = buf if pos == 0 else buf[pos:]
            consumed, reply = framer.next_reply(view, final=final,
                                                search_from=self._searched - pos if pos == 0 else 0)
            if consumed == 0:
                self._searched = len(view)
                break
            pos += consumed
            self._searched = 0
            if reply is not None:
                yield reply
        if pos:
            del buf[:pos]


def decode_stream(data: bytes, chunk_size: int | None = None) -> tuple[list[Reply], FramerCounters]:
    """Decode a whole recorded byte stream (fed in ``chunk_size`` pieces, default at once) to its replies."""
    dec = StreamDecoder()
    replies: list[Reply] = []
    if chunk_size is None:
        replies += dec.feed(data)
    else:
        for start in range(0, len(data), chunk_size):
            replies += dec.feed(data[start:start + chunk_size])
    replies += dec.flush()
    return replies, dec.counters


__all__ = [
    "CHAR_OFFSET",
    "ERROR_CODE_LIMIT",
    "ERROR_CODE_MEANINGS",
    "LINE_PAYLOAD",
    "TIMESTAMP_MODULUS",
    "URG_04LX",
    "Echo",
    "Framer",
    "FramerCounters",
    "Geometry",
    "Reply",
    "ScanRequest",
    "ScanTiming",
    "StreamDecoder",
    "check_char",
    "cluster_values",
    "cmd_bm",
    "cmd_cr",
    "cmd_hs",
    "cmd_ii",
    "cmd_pp",
    "cmd_qt",
    "cmd_rs",
    "cmd_scan",
    "cmd_scip2",
    "cmd_ss",
    "cmd_tm",
    "cmd_vv",
    "decode_reply",
    "decode_stream",
    "decode_unchecked_values",
    "decode_value",
    "decode_values",
    "encode_command",
    "encode_data_block",
    "encode_fields_reply",
    "encode_md_ack",
    "encode_md_reply",
    "encode_reply",
    "encode_scan_reply",
    "encode_status",
    "encode_tm1_reply",
    "encode_value",
    "encode_values",
    "error_code_meaning",
    "laser_scan_from_reply",
    "parse_echo",
    "ranges_from_values",
    "scan_timing",
    "status_is_hardware_fault",
    "status_is_ok",
    "status_meaning",
    "values_from_ranges",
    "with_check",
]
