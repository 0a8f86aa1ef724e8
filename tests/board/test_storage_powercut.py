"""Power-cut campaign on the STM32F405 board's parameter storage (boards/stm32f405/storage.c, as
flashed) over the hostbus flash model (boards/hostbus/flash.c: erase to 0xFF, programming only
clears bits, power lost after any byte programmed or any step of an erase). For every save below,
the power is cut at every flash event of that save, then the blimp boots (fw_init: params_init,
the link's key load): it must come up with exactly the old or exactly the new parameter set (and
key), never a mix and never defaults in place of a stored set. The cuts are counted."""

from __future__ import annotations

import ctypes as C
import json
import struct
import zlib

from tests.board.hostbus import REPO, SECTOR, Blimp
from tools.flash import storage as st

LOAD_OK, LOAD_EMPTY = 0, 1
SLOT_PARAMS, SLOT_SIGNING = 0, 1


def signing_block(key: bytes, ts: int) -> bytes:
    """modules/link.c signing_block_t: magic 'BSIG', version 1, keyed, key, timestamp, CRC-32."""
    head = struct.pack("<IHH32sII", 0x47495342, 1, 1, key, ts & 0xFFFFFFFF, ts >> 32)
    return head + struct.pack("<I", zlib.crc32(head))


def new_values(table, shift: int) -> dict[int, float]:
    """A set that differs from the defaults in every parameter that has room to move (so a
    mix of two sets shows), each value within its [min, max] and of its type."""
    out = {}
    for p in table:
        lo, hi, d = p["min"], p["max"], p["default"]
        if p["type"] == "float":
            v = d + (hi - d) * (0.25 + 0.1 * shift) if hi > d else d - (d - lo) * 0.5
        else:
            v = d + 1 + shift if d + 1 + shift <= hi else (d - 1 if d - 1 >= lo else d)
        if v != d and p["name"] not in ("LOOP_RATE_HZ",):
            out[p["index"]] = float(v)
    return out


class Campaign:
    def __init__(self):
        self.b = Blimp()   # builds the library, and with it build/firmware/gen/params.json
        self.lib = self.b.lib
        self.params = json.loads((REPO / "build/firmware/gen/params.json").read_text())["params"]
        self.count = len(self.params)

    def flash(self) -> tuple[bytes, bytes]:
        out = []
        for s in (0, 1):
            buf = C.create_string_buffer(SECTOR)
            self.lib.hostbus_flash_read(s, buf)
            out.append(buf.raw)
        return out[0], out[1]

    def boot(self, sectors):
        """Power on with these sector contents: the firmware's boot (fw_init)."""
        self.lib.hostbus_flash_cut_after(-1)
        for s in (0, 1):
            self.lib.hostbus_flash_load(s, sectors[s])
        self.lib.fw_init(self.lib.hal_time_us())
        values = tuple(self.lib.param_get(i) for i in range(self.count))
        key = C.create_string_buffer(64)
        has_key = self.lib.hal_storage_load(SLOT_SIGNING, key, 52)
        return self.lib.params_load_result(), values, key.raw[:52] if has_key else None

    def apply(self, values: dict[int, float]):
        for i, v in values.items():
            assert self.lib.param_set(i, C.c_float(v)), (self.params[i]["name"], v)

    def save_params(self, values, cut_after: int) -> None:
        self.apply(values)
        self.lib.hostbus_flash_cut_after(cut_after)
        self.lib.params_save()

    def save_key(self, block: bytes, cut_after: int) -> None:
        self.lib.hostbus_flash_cut_after(cut_after)
        self.lib.hal_storage_save(SLOT_SIGNING, block, len(block))

    def run(self, name, before, save) -> int:
        """Cut the save `save(cut_after)` at every one of its flash events, from the flash state
        `before`; each boot must give the old or the new state. Returns the cuts tried."""
        old = self.boot(before)
        e0 = self.lib.hostbus_flash_events()
        save(-1)
        events = self.lib.hostbus_flash_events() - e0
        assert not self.lib.hostbus_flash_cut() and events > 1000, name   # an erase and a record
        new = self.boot(self.flash())
        assert new != old and new[0] == LOAD_OK, (name, "the uncut save took")
        seen = {"old": 0, "new": 0}
        for k in range(events):
            self.boot(before)
            save(k)
            assert self.lib.hostbus_flash_cut(), (name, k)
            got = self.boot(self.flash())
            # never a mix, never defaults (or nothing) in place of what was stored
            assert got in (old, new), (name, k, got[0])
            seen["old" if got == old else "new"] += 1
        # the commit point is the last byte of the commit word, the save's last flash event: every
        # cut before it boots the old set, the completed save (checked above) the new one
        assert seen == {"old": events, "new": 0}, (name, seen)
        return events


def test_every_power_cut_of_every_save_boots_the_old_or_the_new_set():
    c = Campaign()
    set_a, set_b, set_c = (new_values(c.params, k) for k in range(3))
    blank = (b"\xff" * SECTOR, b"\xff" * SECTOR)
    key1 = signing_block(bytes(range(1, 33)), 10**12)
    key2 = signing_block(bytes(range(50, 82)), 2 * 10**12)
    by_name = {p["name"]: p for p in c.params}
    wrapped = st.record(0xFFFFFFFF, [st.params_block({"SYSID": by_name["SYSID"]["default"]}), key1])

    def state_after(*steps):
        c.boot(blank)
        for step in steps:
            step(-1)
        return c.flash()

    cases = [
        # the first save ever: blank flash (old = defaults, nothing stored) -> set A in sector 0
        ("first save", blank, lambda k: c.save_params(set_a, k)),
        # the second: A in sector 0 -> B into the blank sector 1
        ("second save", state_after(lambda k: c.save_params(set_a, k)),
         lambda k: c.save_params(set_b, k)),
        # the third: both sectors hold records -> the older one (A) is erased and rewritten with C
        ("third save, erasing the older record",
         state_after(lambda k: c.save_params(set_a, k), lambda k: c.save_params(set_b, k)),
         lambda k: c.save_params(set_c, k)),
        # the sequence number wraps (0xFFFFFFFF -> 0), a key beside the parameters is carried over
        ("save across the sequence wrap", (wrapped, b"\xff" * SECTOR),
         lambda k: c.save_params(set_a, k)),
        # a key saved beside stored parameters: the parameters ride along unchanged, the key is
        # the old or the new one
        ("key save beside stored parameters",
         state_after(lambda k: c.save_params(set_b, k), lambda k: c.save_key(key1, k)),
         lambda k: c.save_key(key2, k)),
    ]
    total = 0
    for name, before, save in cases:
        total += c.run(name, before, save)
    print(f"power cuts tried: {total} in {len(cases)} saves, corrupt boots: 0")
    assert total > 5 * 1024
