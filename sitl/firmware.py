"""The real firmware in the loop: build/firmware/sitl/libblimpfw_sitl.so (portable firmware +
firmware/boards/sitl, `make sitl`) loaded once per blimp. The firmware keeps global state, so each
instance is a private copy of the library file loaded with ctypes (dlopen of a distinct path gives
distinct globals). Calls go through the SITL board's C API (firmware/boards/sitl/sitl_board.h).
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
LIB_PATH = REPO / "build" / "firmware" / "sitl" / "libblimpfw_sitl.so"
ENTRY_POINTS = ("fw_init", "fw_step", "fw_loop_period_us")

# Indices of sitl_step's float arrays (sitl_board.h).
IN_GYRO, IN_ACCEL, IN_RANGE, IN_BATTERY, IN_IMU_NEW, IN_ALT_NEW, IN_ALT_VALID = 0, 3, 6, 7, 8, 9, 10
IN_COUNT = 11
OUT_ROTOR, OUT_TX_RADIO, OUT_TX_WIRED, OUT_REBOOTS = 0, 4, 5, 6
OUT_COUNT = 7
SERIAL_RADIO, SERIAL_WIRED = 0, 1


class FirmwareMissing(RuntimeError):
    """The SITL library cannot be built or lacks the firmware's entry points."""


_built = False


def build(force: bool = False) -> Path:
    """`make fw-sitl` (what `make sitl` runs), once per process unless forced; returns the library
    path or raises FirmwareMissing."""
    global _built
    if _built and not force and LIB_PATH.exists():
        return LIB_PATH
    proc = subprocess.run(["make", "--no-print-directory", "-s", "fw-sitl"], cwd=REPO,
                          capture_output=True, text=True)
    if proc.returncode != 0 or not LIB_PATH.exists():
        raise FirmwareMissing(f"make fw-sitl failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    _built = True
    return LIB_PATH


def assume_built() -> None:
    """This process's firmware library was brought up to date by the process that started it
    (a campaign builds once, then starts its workers): build() skips `make`."""
    global _built
    _built = True


_entry_points_seen: dict[tuple, list[str]] = {}    # (path, mtime, size) -> what nm found missing


def missing_entry_points(path: Path = LIB_PATH) -> list[str]:
    """Firmware entry points the built library does not define (nm -D), all if none is built.
    nm runs once per version of the file in a process."""
    if not path.exists():
        return list(ENTRY_POINTS)
    st = path.stat()
    key = (str(path), st.st_mtime_ns, st.st_size)
    if key not in _entry_points_seen:
        out = subprocess.run(["nm", "-D", "--defined-only", str(path)], capture_output=True,
                             text=True).stdout
        defined = {line.split()[-1] for line in out.splitlines() if line.strip()}
        _entry_points_seen[key] = [name for name in ENTRY_POINTS if name not in defined]
    return list(_entry_points_seen[key])


class FirmwareInstance:
    """One blimp's firmware: a private copy of the library and its board API."""

    def __init__(self, lib_path: Path, workdir: Path, index: int, storage_dir: Path | None = None,
                 inputs: np.ndarray | None = None, outputs: np.ndarray | None = None):
        self.path = workdir / f"libblimpfw_sitl_{index}.so"
        shutil.copyfile(lib_path, self.path)
        lib = ctypes.CDLL(str(self.path))
        self.lib = lib
        u64, vp, sz, u8 = ctypes.c_uint64, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_uint8
        lib.sitl_board_reset.argtypes = []
        lib.sitl_storage_dir.argtypes = [ctypes.c_char_p]
        lib.sitl_storage_dir.restype = ctypes.c_int
        lib.sitl_boot.argtypes = [u64]
        lib.sitl_reboot.argtypes = [u64]
        lib.sitl_step.argtypes = [u64, vp, u64, u64, vp]
        lib.sitl_serial_inject.argtypes = [u8, vp, sz]
        lib.sitl_serial_inject.restype = sz
        lib.sitl_serial_take.argtypes = [u8, vp, sz]
        lib.sitl_serial_take.restype = sz
        lib.sitl_loop_period_us.restype = ctypes.c_uint32
        lib.param_find.argtypes = [ctypes.c_char_p]
        lib.param_find.restype = ctypes.c_int
        lib.param_try_set.argtypes = [ctypes.c_int, ctypes.c_float]
        lib.param_try_set.restype = ctypes.c_int
        lib.param_get.argtypes = [ctypes.c_int]
        lib.param_get.restype = ctypes.c_float
        lib.params_save.restype = ctypes.c_bool
        # sitl_step's arrays: given (rows of FirmwareSet's (N, COUNT) arrays) or owned
        self.inputs = np.zeros(IN_COUNT, np.float32) if inputs is None else inputs
        self.outputs = np.zeros(OUT_COUNT, np.float32) if outputs is None else outputs
        for a, count in ((self.inputs, IN_COUNT), (self.outputs, OUT_COUNT)):
            if a.shape != (count,) or a.dtype != np.float32 or not a.flags.c_contiguous:
                raise ValueError("sitl_step arrays must be contiguous float32 of their count")
        self._in_ptr = self.inputs.ctypes.data
        self._out_ptr = self.outputs.ctypes.data
        self._buf = ctypes.create_string_buffer(16384)
        self._step = lib.sitl_step
        self.reboots_seen = 0
        lib.sitl_board_reset()
        if storage_dir is not None:
            storage_dir.mkdir(parents=True, exist_ok=True)
            if lib.sitl_storage_dir(str(storage_dir).encode()) != 0:
                raise ValueError(f"storage path too long: {storage_dir}")

    def boot(self, now_us: int) -> None:
        self.lib.sitl_boot(now_us)

    def reboot(self, now_us: int) -> None:
        self.lib.sitl_reboot(now_us)

    def period_us(self) -> int:
        return int(self.lib.sitl_loop_period_us())

    def set_param(self, name: str, value: float) -> None:
        pid = self.lib.param_find(name.encode())
        if pid < 0:
            raise KeyError(f"firmware has no parameter {name}")
        if self.lib.param_try_set(pid, float(value)) != 0:
            raise ValueError(f"firmware refused {name} = {value}")

    def get_param(self, name: str) -> float:
        pid = self.lib.param_find(name.encode())
        if pid < 0:
            raise KeyError(f"firmware has no parameter {name}")
        return float(self.lib.param_get(pid))

    def save_params(self) -> bool:
        return bool(self.lib.params_save())

    def step(self, now_us: int, imu_time_us: int, alt_time_us: int) -> np.ndarray:
        """One main-loop tick with self.inputs filled in; returns self.outputs."""
        self._step(now_us, self._in_ptr, imu_time_us, alt_time_us, self._out_ptr)
        return self.outputs

    def inject(self, port: int, data: bytes) -> int:
        return int(self.lib.sitl_serial_inject(port, data, len(data)))

    def take(self, port: int) -> bytes:
        chunks = []
        while True:
            n = self.lib.sitl_serial_take(port, self._buf, len(self._buf))
            if n == 0:
                break
            chunks.append(self._buf.raw[:n])
        return b"".join(chunks)


class FirmwareSet:
    """N firmware instances sharing one temporary folder for their library copies."""

    def __init__(self, n: int, storage_root: Path | None = None, lib_path: Path | None = None):
        path = lib_path or build()
        missing = missing_entry_points(path)
        if missing:
            raise FirmwareMissing(f"{path} lacks firmware entry points: {', '.join(missing)}")
        self._tmp = tempfile.TemporaryDirectory(prefix="blimp-sitl-")
        work = Path(self._tmp.name)
        # every instance's sitl_step inputs and outputs are rows of these: the World fills
        # and reads all blimps' at once
        self.inputs = np.zeros((n, IN_COUNT), np.float32)
        self.outputs = np.zeros((n, OUT_COUNT), np.float32)
        self.instances = [
            FirmwareInstance(path, work, k,
                             None if storage_root is None else storage_root / f"blimp{k + 1}",
                             self.inputs[k], self.outputs[k])
            for k in range(n)]

    def __len__(self) -> int:
        return len(self.instances)

    def __getitem__(self, k: int) -> FirmwareInstance:
        return self.instances[k]

    def close(self) -> None:
        self.instances = []
        self._tmp.cleanup()
