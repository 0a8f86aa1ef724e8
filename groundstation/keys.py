"""`blimp-gs keys` (issue 10; DESIGN.md contract 6): a swarm key file (64 hex digits, the
swarm file's `signing_key_hex`, mode 0600) and its installation on a blimp with SETUP_SIGNING
over a link the operator trusts (the wired serial port), checked by a signed request that the
blimp must answer, signed, with the same key; `clear_key` drops a blimp's key over that link.
Each reports what the blimp answered.
"""

from __future__ import annotations

import os
import secrets
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mavlink_dialect
from groundstation.link import verifying_mavlink

KEY_BYTES = 32
SIGNING_EPOCH_UNIX_S = 1420070400        # 2015-01-01, MAVLink signing timestamps count from it


def new_key_file(path: str | Path) -> bytes:
    """Create `path` (it must not exist) holding a fresh random key as 64 hex digits, readable
    and writable by its owner only."""
    key = secrets.token_bytes(KEY_BYTES)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        os.fchmod(fd, 0o600)             # whatever the umask
        os.write(fd, (key.hex() + "\n").encode())
    finally:
        os.close(fd)
    return key


def read_key_file(path: str | Path) -> bytes:
    text = Path(path).read_text(encoding="ascii").strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise ValueError(f"{path}: expected {2 * KEY_BYTES} hex digits ({KEY_BYTES} bytes)")
    return key


def signing_timestamp(unix_s: float | None = None) -> int:
    """Now in MAVLink signing units (10 us since 2015-01-01)."""
    return int(((time.time() if unix_s is None else unix_s) - SIGNING_EPOCH_UNIX_S) * 100_000)


def find_sysid(transport: Any, wait: Callable[[float], None] = time.sleep, tries: int = 50,
               step_s: float = 0.1) -> int | None:
    """The system id of the blimp at the other end: the first autopilot heartbeat's. A GCS
    heartbeat goes out at each poll (a UDP peer learns where to answer). None: nothing heard."""
    d = mavlink_dialect.load()
    rx = d.MAVLink(None)
    rx.robust_parsing = True
    hello = d.MAVLink(None, srcSystem=255, srcComponent=190)
    for _ in range(tries):
        transport.write(d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID,
                                                    0, 0, 0, 3).pack(hello))
        hello.seq = (hello.seq + 1) % 256
        data = transport.recv(4096)
        beats = [m for m in (rx.parse_buffer(bytes(data)) or [] if data else [])
                 if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1]
        if beats:
            return beats[0].get_srcSystem()
        wait(step_s)
    return None


def setup_signing(transport: Any, key: bytes, sysid: int, timestamp: int,
                  wait: Callable[[float], None] = time.sleep, tries: int = 10,
                  step_s: float = 0.1) -> str | None:
    """Send SETUP_SIGNING (`key`, all zeros to clear) to blimp `sysid`, unsigned, and return
    what the blimp said about it (its STATUSTEXT: "signing: key set, signed traffic only",
    "signing: key cleared, link open", "signing: key NOT saved", "SETUP_SIGNING refused: ..."),
    or None when it said nothing within `tries` polls."""
    d = mavlink_dialect.load()
    tx = d.MAVLink(None, srcSystem=255, srcComponent=190)
    plain = d.MAVLink(None)               # the blimp's answer, whatever key it signs with
    plain.robust_parsing = True
    transport.write(d.MAVLink_setup_signing_message(sysid, 1, list(key), timestamp).pack(tx))
    for _ in range(tries):
        wait(step_s)
        data = transport.recv(4096)
        for m in (plain.parse_buffer(bytes(data)) or [] if data else []):
            if (m.get_type() == "STATUSTEXT" and m.get_srcSystem() == sysid
                    and (m.text.startswith("signing:") or "SETUP_SIGNING refused" in m.text)):
                return m.text
    return None


def install_key(transport: Any, key: bytes, sysid: int | None = None,
                wait: Callable[[float], None] = time.sleep, tries: int = 50,
                step_s: float = 0.1, timestamp: int | None = None) -> tuple[bool, str]:
    """SETUP_SIGNING `key` on the blimp at the other end of `transport` (recv()/write() bytes,
    as groundstation.link.open_transport gives), then prove it with `verify_key`. `sysid` None:
    the first heartbeat's. `timestamp`: the signing clock to set (default now); over the wired
    port the blimp takes it even when its own clock is ahead. `wait(step_s)` passes time between
    polls (a sleep; a simulator's step in tests); at most `tries` polls per phase. Returns (ok,
    what happened): what the blimp answered, and whether a signed request was answered."""
    ts = signing_timestamp() if timestamp is None else timestamp
    if sysid is None:
        sysid = find_sysid(transport, wait, tries, step_s)
        if sysid is None:
            return False, "no heartbeat from a blimp on this port"
    said = setup_signing(transport, key, sysid, ts, wait, min(tries, 10), step_s)
    if said is not None and "refused" in said:
        return False, f"blimp {sysid}: {said}; its key is unchanged"
    ok, text = verify_key(transport, key, sysid, wait, tries, step_s, ts + 1)
    heard = f"the blimp said \"{said}\"" if said else "the blimp said nothing about it"
    if ok and said == "signing: key NOT saved":
        return True, f"blimp {sysid}: key in force but NOT saved ({heard}): it is lost at reboot"
    if ok:
        return True, f"blimp {sysid}: key installed ({heard}); a signed request was answered signed"
    return False, f"{text}; {heard}"


def clear_key(transport: Any, sysid: int | None = None,
              wait: Callable[[float], None] = time.sleep, tries: int = 50,
              step_s: float = 0.1, timestamp: int | None = None) -> tuple[bool, str]:
    """SETUP_SIGNING with an all-zero key over a trusted link: the blimp drops its key and
    obeys unsigned traffic again. Proved by an unsigned request that comes back answered
    (a keyed blimp ignores it). Returns (ok, what happened)."""
    ts = signing_timestamp() if timestamp is None else timestamp
    if sysid is None:
        sysid = find_sysid(transport, wait, tries, step_s)
        if sysid is None:
            return False, "no heartbeat from a blimp on this port"
    said = setup_signing(transport, bytes(KEY_BYTES), sysid, ts, wait, min(tries, 10), step_s)
    if said is not None and "refused" in said:
        return False, f"blimp {sysid}: {said}; its key is unchanged"
    if request_answered(transport, sysid, None, wait, tries, step_s, ts + 1):
        return True, (f"blimp {sysid}: key cleared (the blimp said \"{said}\"); it obeys "
                      "unsigned traffic now")
    return False, f"blimp {sysid}: no unsigned answer after clearing; it may still hold a key"


def request_answered(transport: Any, sysid: int, key: bytes | None, wait: Callable[[float], None],
              tries: int, step_s: float, timestamp: int, refusals: list[str] | None = None) -> bool:
    """A COMMAND_LONG REQUEST_MESSAGE(AUTOPILOT_VERSION), signed with `key` (None: unsigned),
    answered by blimp `sysid` with an accepted COMMAND_ACK, signed with `key` when there is one
    (pymavlink checks the signature). The request is signed above every timestamp seen from the
    blimp, as pymavlink signs (a blimp's clock may be ahead of ours). STATUSTEXT refusals are
    appended to `refusals`."""
    d = mavlink_dialect.load()
    tx = d.MAVLink(None, srcSystem=255, srcComponent=190)
    rx = verifying_mavlink(d)(None)       # a forged frame cannot move its streams
    rx.robust_parsing = True
    if key is not None:
        tx.signing.secret_key = key
        tx.signing.link_id = sysid & 0xFF
        tx.signing.timestamp = timestamp
        tx.signing.sign_outgoing = True
        rx.signing.secret_key = key
        rx.signing.allow_unsigned_callback = lambda _mav, _msgid: False
    plain = d.MAVLink(None)               # reads the blimp's STATUSTEXT whatever its key
    plain.robust_parsing = True
    request = d.MAVLink_command_long_message(sysid, 1, d.MAV_CMD_REQUEST_MESSAGE, 0,
                                             float(d.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
                                             0, 0, 0, 0, 0, 0)
    for i in range(tries):
        if i % 5 == 0:
            if key is not None:
                tx.signing.timestamp = max(tx.signing.timestamp, rx.signing.timestamp + 1)
            transport.write(request.pack(tx))
            tx.seq = (tx.seq + 1) % 256
        wait(step_s)
        data = transport.recv(4096)
        if not data:
            continue
        if refusals is not None:
            refusals += [m.text for m in plain.parse_buffer(bytes(data)) or []
                         if m.get_type() == "STATUSTEXT" and "refused" in m.text]
        for m in rx.parse_buffer(bytes(data)) or []:
            if (m.get_type() == "COMMAND_ACK" and m.command == d.MAV_CMD_REQUEST_MESSAGE
                    and m.get_srcSystem() == sysid and (key is None or m.get_signed())
                    and m.result == d.MAV_RESULT_ACCEPTED):
                return True
    return False


def verify_key(transport: Any, key: bytes, sysid: int,
               wait: Callable[[float], None] = time.sleep, tries: int = 50,
               step_s: float = 0.1, timestamp: int | None = None) -> tuple[bool, str]:
    """A COMMAND_LONG REQUEST_MESSAGE(AUTOPILOT_VERSION) signed with `key` must come back as a
    COMMAND_ACK signed with `key` (pymavlink checks the signature; unsigned is not believed).
    A refusal the blimp reports (STATUSTEXT) is quoted in the answer."""
    refusals: list[str] = []
    ts = signing_timestamp() if timestamp is None else timestamp
    if request_answered(transport, sysid, key, wait, tries, step_s, ts, refusals):
        return True, f"blimp {sysid}: key installed; a signed request was answered signed"
    why = f" ({refusals[-1]})" if refusals else ""
    return False, f"blimp {sysid}: no signed answer with this key{why}"
