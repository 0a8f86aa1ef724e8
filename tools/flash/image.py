"""The firmware image header (firmware/boards/stm32f405/image.h, 64 bytes at offset 0x200 of the
.bin): parse, check against a chip and board, and `patch` (after the link: image_size and the
CRC-32 of the whole .bin with the CRC field zeroed). `size` prints the flash / static RAM report
from the ELF's section headers.   python -m tools.flash.image patch|show|size FILE..."""

from __future__ import annotations

import struct
import sys
import zlib
from dataclasses import dataclass
from pathlib import Path

HEADER_OFFSET = 0x200
HEADER_FORMAT = "<IHHIIIIIIIII20s"
HEADER_SIZE = struct.calcsize(HEADER_FORMAT)
CRC_OFFSET = HEADER_OFFSET + 28          # image_crc's offset in the .bin
SIZE_OFFSET = HEADER_OFFSET + 24
MAGIC = 0x504D4C42                       # "BLMP"
HEADER_VERSION = 1
FLASH_BAR = 128 * 1024                   # [bytes] issue 8: flash <= 128 KiB
RAM_BAR = 32 * 1024                      # [bytes] static RAM <= 32 KiB

BOARDS = {0x0405: "stm32f405 blimp board v1"}
assert HEADER_SIZE == 64


class ImageError(ValueError):
    """The file is not a valid image (or not one for this chip / board)."""


@dataclass(frozen=True)
class ImageHeader:
    board_id: int
    chip_id: int
    fw_version: int            # MAVLink flight_sw_version: major<<24 | minor<<16 | patch<<8 | type
    dialect_crc: int
    load_address: int
    image_size: int
    image_crc: int
    keep_start: int            # storage the flasher must neither erase nor write
    keep_end: int
    flags: int

    @property
    def version_text(self) -> str:
        return version_text(self.fw_version)

    @property
    def board_name(self) -> str:
        return BOARDS.get(self.board_id, f"unknown board 0x{self.board_id:04x}")


def version_text(v: int) -> str:
    kinds = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}
    return f"{v >> 24}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF} {kinds.get(v & 0xFF, hex(v & 0xFF))}"


def image_crc(data: bytes) -> int:
    """CRC-32 of the image with its CRC field read as zero."""
    z = bytearray(data)
    z[CRC_OFFSET:CRC_OFFSET + 4] = b"\0\0\0\0"
    return zlib.crc32(bytes(z)) & 0xFFFFFFFF


def parse(data: bytes, check_crc: bool = True) -> ImageHeader:
    """The header of an image; ImageError when it is missing, truncated or corrupt."""
    if len(data) < HEADER_OFFSET + HEADER_SIZE:
        raise ImageError(f"image too short ({len(data)} bytes): no header at 0x{HEADER_OFFSET:x}")
    f = struct.unpack_from(HEADER_FORMAT, data, HEADER_OFFSET)
    magic, hver = f[0], f[1]
    if magic != MAGIC:
        raise ImageError(f"no image header (magic 0x{magic:08x}, expected 0x{MAGIC:08x} 'BLMP'): "
                         "not a blimp firmware image")
    if hver != HEADER_VERSION:
        raise ImageError(f"image header version {hver}, this tool reads {HEADER_VERSION}")
    h = ImageHeader(board_id=f[2], chip_id=f[3], fw_version=f[4], dialect_crc=f[5],
                    load_address=f[6], image_size=f[7], image_crc=f[8], keep_start=f[9],
                    keep_end=f[10], flags=f[11])
    if check_crc:
        if h.image_size != len(data):
            raise ImageError(f"image is {len(data)} bytes but its header says {h.image_size}: "
                             "truncated or padded")
        crc = image_crc(data)
        if crc != h.image_crc:
            raise ImageError(f"image CRC mismatch (computed 0x{crc:08x}, header "
                             f"0x{h.image_crc:08x}): the file is corrupt")
    return h


def check_target(h: ImageHeader, chip_id: int | None = None, board_id: int | None = None) -> None:
    """ImageError unless the image is built for this chip and board."""
    if chip_id is not None and h.chip_id != chip_id:
        raise ImageError(f"image is for chip id 0x{h.chip_id:03x} but the device reports "
                         f"0x{chip_id:03x}: refusing to flash")
    if board_id is not None and h.board_id != board_id:
        raise ImageError(f"image is for {h.board_name} (0x{h.board_id:04x}), not board "
                         f"0x{board_id:04x}: refusing to flash")


def patch(path: Path) -> ImageHeader:
    data = bytearray(path.read_bytes())
    parse(bytes(data), check_crc=False)
    struct.pack_into("<I", data, SIZE_OFFSET, len(data))
    struct.pack_into("<I", data, CRC_OFFSET, image_crc(bytes(data)))
    path.write_bytes(bytes(data))
    return parse(bytes(data))


def elf_sections(path: Path) -> list[tuple[str, int, int, int]]:
    """(name, flags, address, size) of each section of a 32-bit little-endian ELF."""
    b = path.read_bytes()
    if b[:4] != b"\x7fELF" or b[4] != 1:
        raise ImageError(f"{path}: not a 32-bit ELF")
    shoff, = struct.unpack_from("<I", b, 0x20)
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", b, 0x2E)
    heads = [struct.unpack_from("<IIIIIIIIII", b, shoff + i * shentsize) for i in range(shnum)]
    stroff = heads[shstrndx][4]

    def name(off: int) -> str:
        return b[stroff + off:b.index(b"\0", stroff + off)].decode()

    return [(name(h[0]), h[2], h[3], h[5]) for h in heads]


def usage(elf: Path) -> tuple[int, int]:
    """[bytes] flash (everything loaded into flash) and static RAM (.data + .bss, not the stack)."""
    flash = ram = 0
    for name, flags, addr, size in elf_sections(elf):
        if not flags & 0x2:                 # SHF_ALLOC
            continue
        if 0x08000000 <= addr < 0x08100000:
            flash += size
        elif name == ".data":
            flash += size
            ram += size
        elif 0x20000000 <= addr < 0x20020000:
            ram += size
    return flash, ram


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) < 2 or args[0] not in ("patch", "show", "size"):
        print(__doc__, file=sys.stderr)
        return 2
    try:
        if args[0] == "patch":
            h = patch(Path(args[1]))
            print(f"image header: {h.board_name}, firmware {h.version_text}, dialect "
                  f"{h.dialect_crc:08x}, {h.image_size} bytes, crc {h.image_crc:08x}")
        elif args[0] == "show":
            h = parse(Path(args[1]).read_bytes())
            print(h)
        else:
            flash, ram = usage(Path(args[1]))
            print(f"stm32f405 image: flash {flash} B ({100 * flash / FLASH_BAR:.0f}% of 128 KiB), "
                  f"static RAM {ram} B ({100 * ram / RAM_BAR:.0f}% of 32 KiB), 8 KiB stack apart")
    except (ImageError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
