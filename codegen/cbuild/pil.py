"""Processor in the loop: the Cortex-M4F and Cortex-M0 builds of the C firmware on the unicorn emulator.

    elfs = build_elfs(params)              make -C c_export pil: the cm4f / cm0 library objects linked
                                           whole with the test shim (cached by content, like build.py)
    lib = PilLib(elfs["m4"], "m4", expect_sha256=cgen.provenance(params))
    CTopTracker(lib, params, "lqr")        ... the bindings' classes run on the emulated core unchanged
    lib.stats["ddt_tracker_step"]          calls, instructions (sum, worst), deepest stack [bytes]

`PilLib` has the attributes of `bindings.CLib` (`tracker_step`, `lqr_step`, ..., the shim's helpers):
each takes the same ctypes arguments, copies the records a pointer argument points to into the
emulator's RAM (the ddt_types.h layouts, checked on the core through the shim's `ddt_test_layout`),
calls the function on the core (AAPCS: R0-R3, then the stack; LR at a stop address), copies the
records back and returns what ctypes would (a pointer into the caller's record, an int, bytes).
So `replay(CBackend(lib), vectors)` and `run_case(..., tracker=CTopTracker(lib, ...))` run the
ARM code with no second implementation of the bindings.

Counting: a block hook adds the number of Thumb instructions of each executed translation block
(decoded once per block from the flash image: a halfword whose top five bits are 0b11101, 0b11110
or 0b11111 starts a 32-bit instruction); `count="code"` uses an instruction hook instead (slower,
the reference the tests compare the block count with). The block count is the instructions issued:
an IT-block instruction whose condition fails is issued as a NOP (it takes its slot on the core) and
counted; the instruction hook does not fire for it, so on the M4F the code count is lower by exactly
those (tests/test_pil.py follows the IT state through the executed stream, since unicorn also ends a
translation block at each 1 KiB page and a block can then begin inside an IT block). Stack: before each call the region below the
stack pointer is painted with a pattern; after it, the lowest changed word gives the deepest use.
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ddtrack.codegen import cgen
from ddtrack.codegen.cbuild import build as cbuild
from ddtrack.codegen.cbuild.bindings import _API, _LAYOUT, _SHIM, CFirmwareError
from ddtrack.firmware.params import FirmwareParams

CORES = ("m4", "m0")
_TARGET = {"m4": "cm4f", "m0": "cm0"}
CORE_NAMES = {"m4": "Cortex-M4F", "m0": "Cortex-M0"}

FLASH_BASE, FLASH_SIZE = 0x0000_0000, 0x0010_0000
RAM_BASE, RAM_SIZE = 0x2000_0000, 0x0001_0000
STOP = FLASH_BASE + 0x100  # the return address the calls stop at (below the linked code at 0x1000)
ARGS_BASE = RAM_BASE + 0x1000  # one slot per pointer argument
SLOT = 0x200
STACK_TOP = RAM_BASE + RAM_SIZE
STACK_ARGS = 16  # bytes above the call's SP for arguments beyond R3
PAINT = 2048  # bytes painted below the call's SP (the deepest step uses about 150)
PATTERN = 0xA5  # a byte; a word the code stores that is 0xA5A5A5A5 at the deepest point would be missed
MAX_INSTRUCTIONS = 2_000_000  # per call: a runaway loop stops with an error


class PilError(CFirmwareError):
    pass


try:
    import unicorn
    from unicorn import arm_const as _arm

    _ARG_REGS = (_arm.UC_ARM_REG_R0, _arm.UC_ARM_REG_R1, _arm.UC_ARM_REG_R2, _arm.UC_ARM_REG_R3)
    _RESULT_REGS = (_arm.UC_ARM_REG_R0, _arm.UC_ARM_REG_R1, _arm.UC_ARM_REG_PC, _arm.UC_ARM_REG_SP)
except ImportError:  # the optional `pil` extra (pyproject); without it PIL says so at use
    unicorn = None


def _require() -> None:
    """A one-line PilError when the `pil` extra (unicorn, pyelftools) is missing, before anything is built."""
    try:
        import elftools  # noqa: F401
    except ImportError:
        elftools = None
    if unicorn is None or elftools is None:
        raise PilError("--arith pil-m4 / pil-m0 need unicorn and pyelftools: pip install 'ddtrack[pil]'")


# ---- build ------------------------------------------------------------------------------------------

ARM_CC = "arm-none-eabi-gcc"


def build_elfs(params: FirmwareParams, root: Path | None = None) -> dict[str, Path]:
    """`make -C c_export pil` with the headers generated for `params`: {'m4': cm4f/pil.elf, 'm0': cm0/pil.elf},
    cached by content (sources, generated headers, compiler) as `build.build_host_lib` caches the host library."""
    if shutil.which(ARM_CC) is None:
        raise PilError("arm-none-eabi-gcc not found (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi)")
    memo = (cgen.provenance(params), str(root))
    if memo in _ELFS and all(p.exists() for p in _ELFS[memo].values()):
        return _ELFS[memo]
    _ELFS[memo] = _build_elfs(params, root)
    return _ELFS[memo]


_ELFS: dict[tuple[str, str], dict[str, Path]] = {}


def _build_elfs(params: FirmwareParams, root: Path | None) -> dict[str, Path]:
    files = cgen.generate(params)
    key = "pil-" + hashlib.sha256(json.dumps([cbuild._sources_digest(), files, cbuild.compiler_id(ARM_CC)]).encode()
                                  ).hexdigest()[:20]
    roots = [Path(root)] if root else [cbuild.cache_root(), Path(tempfile.gettempdir()) / "ddtrack-cbuild"]

    def elfs(base: Path) -> dict[str, Path]:
        return {c: base / key / _TARGET[c] / "pil.elf" for c in CORES}

    for base in roots:
        if all(p.exists() for p in elfs(base).values()):
            return elfs(base)
    why = None
    for base in roots:
        try:
            out = base / key
            out.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{key}-", dir=out.parent))
            try:
                cgen.write_outputs(files, tmp / "generated")
                cbuild.make(["pil"], tmp / "generated", tmp)
                try:
                    os.replace(tmp, out)
                except OSError:
                    if not all(p.exists() for p in elfs(base).values()):
                        raise
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
            return elfs(base)
        except OSError as exc:
            why = exc
    raise PilError(f"no writable folder to build the PIL firmware in ({why})")


def load(params: FirmwareParams, core: str, count: str = "block") -> PilLib:
    """The firmware for `params` on the emulated `core` ('m4' or 'm0')."""
    if core not in CORES:
        raise PilError(f"core = {core!r}: must be one of {', '.join(CORES)}")
    _require()
    return PilLib(build_elfs(params)[core], core, expect_sha256=cgen.provenance(params), count=count)


# ---- the emulated core ------------------------------------------------------------------------------

@dataclass
class CallStats:
    """Per function: calls, instructions (sum, worst, last), deepest stack [bytes below the call's SP]."""

    calls: int = 0
    instructions: int = 0
    worst: int = 0
    best: int = 0
    stack: int = 0

    @property
    def mean(self) -> float:
        return self.instructions / self.calls if self.calls else 0.0

    def add(self, n: int, stack: int) -> None:
        self.best = n if self.calls == 0 else min(self.best, n)
        self.calls += 1
        self.instructions += n
        self.worst = max(self.worst, n)
        self.stack = max(self.stack, stack)


def thumb_count(code: bytes) -> int:
    """Thumb instructions in `code` (16- and 32-bit encodings, ARM DDI 0403 A5.1)."""
    n = i = 0
    end = len(code) - 1
    while i < end:
        hw = code[i] | (code[i + 1] << 8)
        i += 4 if (hw >> 11) in (0b11101, 0b11110, 0b11111) else 2
        n += 1
    return n


class Core:
    """One unicorn Cortex-M engine with an ELF loaded: `call(name, regs, stack_words)` -> R0, R1."""

    def __init__(self, elf: Path, core: str, count: str = "block") -> None:
        _require()
        from elftools.elf.elffile import ELFFile
        arm = _arm
        if count not in ("block", "code"):
            raise PilError(f"count = {count!r}: 'block' or 'code'")
        self.core, self.elf = core, Path(elf)
        self.uc = uc = unicorn.Uc(unicorn.UC_ARCH_ARM, unicorn.UC_MODE_THUMB | unicorn.UC_MODE_MCLASS)
        uc.ctl_set_cpu_model(arm.UC_CPU_ARM_CORTEX_M4 if core == "m4" else arm.UC_CPU_ARM_CORTEX_M0)
        uc.mem_map(FLASH_BASE, FLASH_SIZE)
        uc.mem_map(RAM_BASE, RAM_SIZE)
        self.symbols: dict[str, int] = {}
        self.sizes: dict[str, int] = {}
        with open(self.elf, "rb") as f:
            e = ELFFile(f)
            for seg in e.iter_segments():
                if seg["p_type"] != "PT_LOAD":
                    continue
                data = seg.data()
                uc.mem_write(seg["p_vaddr"], data + bytes(seg["p_memsz"] - len(data)))  # .bss zeroed
            for sym in e.get_section_by_name(".symtab").iter_symbols():
                if sym.name and sym["st_info"]["type"] in ("STT_FUNC", "STT_OBJECT"):
                    self.symbols[sym.name] = sym["st_value"]
                    self.sizes[sym.name] = sym["st_size"]
        self._flash = bytes(uc.mem_read(FLASH_BASE, FLASH_SIZE))
        self._blocks: dict[tuple[int, int], int] = {}
        self.n = 0
        self._paint = bytes([PATTERN]) * PAINT
        self._pattern = bytes([PATTERN])
        if count == "block":
            uc.hook_add(unicorn.UC_HOOK_BLOCK, self._on_block)
        else:
            uc.hook_add(unicorn.UC_HOOK_CODE, self._on_code)

    def _on_block(self, uc, address, size, _):
        key = (address, size)
        c = self._blocks.get(key)
        if c is None:
            c = self._blocks[key] = thumb_count(self._flash[address:address + size])
        self.n += c
        if self.n > MAX_INSTRUCTIONS:
            uc.emu_stop()

    def _on_code(self, uc, address, size, _):
        self.n += 1
        if self.n > MAX_INSTRUCTIONS:
            uc.emu_stop()

    def address(self, name: str) -> int:
        try:
            return self.symbols[name]
        except KeyError:
            raise PilError(f"{self.elf} has no function {name}") from None

    def call(self, name: str, regs: list[int], stack_words: list[int]) -> tuple[int, int, int, int]:
        """Run `name` to its return: (R0, R1, instructions, deepest stack in bytes)."""
        arm = _arm
        uc = self.uc
        sp = STACK_TOP - STACK_ARGS
        if len(stack_words) * 4 > STACK_ARGS:
            raise PilError(f"{name}: too many stack arguments")
        if stack_words:
            uc.mem_write(sp, b"".join((w & 0xFFFF_FFFF).to_bytes(4, "little") for w in stack_words))
        uc.mem_write(sp - PAINT, self._paint)
        uc.reg_write_batch([*zip(_ARG_REGS, [v & 0xFFFF_FFFF for v in regs]), (arm.UC_ARM_REG_SP, sp),
                            (arm.UC_ARM_REG_LR, STOP | 1)])
        self.n = 0
        try:
            uc.emu_start(self.address(name) | 1, STOP)
        except unicorn.UcError as exc:
            pc = uc.reg_read(arm.UC_ARM_REG_PC)
            raise PilError(f"{name} on the {CORE_NAMES[self.core]}: {exc} at pc 0x{pc:x}") from None
        r0, r1, pc, sp_after = uc.reg_read_batch(_RESULT_REGS)
        if pc != STOP:
            raise PilError(f"{name} on the {CORE_NAMES[self.core]} did not return within "
                           f"{MAX_INSTRUCTIONS:,} instructions (pc 0x{pc:x})")
        if sp_after != sp:
            raise PilError(f"{name}: the stack pointer is not restored")
        painted = bytes(uc.mem_read(sp - PAINT, PAINT))
        untouched = (PAINT - len(painted.lstrip(self._pattern))) & ~3  # whole words still painted
        depth = PAINT - untouched
        if depth >= PAINT:
            raise PilError(f"{name} used {PAINT} bytes of stack or more (the painted region)")
        return r0, r1, self.n, depth

    def read(self, address: int, size: int) -> bytes:
        return bytes(self.uc.mem_read(address, size))

    def cstring(self, address: int, limit: int = 256) -> bytes:
        data = self.read(address, limit)
        return data.split(b"\0", 1)[0]


# ---- the CLib API over the core ---------------------------------------------------------------------

_INT64 = (ctypes.c_int64,)
_SIGNED32 = (ctypes.c_int32, ctypes.c_int)


def _signed32(v: int) -> int:
    return v - (1 << 32) if v & 0x8000_0000 else v


class _PilFunction:
    """One firmware function on the core with ctypes' calling interface (restype, argtypes from bindings)."""

    def __init__(self, lib: PilLib, name: str, restype, argtypes) -> None:
        self.lib, self.name, self.restype, self.argtypes = lib, name, restype, argtypes
        self.stats = lib.stats.setdefault(name, CallStats())
        self._pointer = [isinstance(a, type) and issubclass(a, ctypes._Pointer) for a in argtypes]
        lib.core.address(name)  # fails now if the ELF lacks it

    def __call__(self, *args):
        core = self.lib.core
        words: list[int] = []
        held: list[tuple[int, object, int]] = []  # (address in RAM, host record, size)
        for i, (a, t, is_ptr) in enumerate(zip(args, self.argtypes, self._pointer)):
            if is_ptr:
                if a is None:
                    words.append(0)
                    continue
                obj = a._obj if hasattr(a, "_obj") else a.contents  # byref(x) or pointer(x)
                size = ctypes.sizeof(obj)
                if size > SLOT:
                    raise PilError(f"{self.name}: a {size}-byte record does not fit a {SLOT}-byte slot")
                addr = ARGS_BASE + i * SLOT
                core.uc.mem_write(addr, ctypes.string_at(ctypes.addressof(obj), size))
                held.append((addr, obj, size))
                words.append(addr)
            elif t in _INT64:
                if len(words) % 2 and len(words) < 4:
                    words.append(0)  # AAPCS: a 64-bit argument starts at an even register
                v = int(a) & 0xFFFF_FFFF_FFFF_FFFF
                words += [v & 0xFFFF_FFFF, v >> 32]
            else:
                words.append(int(a))
        r0, r1, n, depth = core.call(self.name, words[:4], words[4:])
        for addr, obj, size in held:
            ctypes.memmove(ctypes.addressof(obj), core.read(addr, size), size)
        self.stats.add(n, depth)
        self.lib.last = (self.name, n, depth)
        return self._result(r0, r1, held)

    def _result(self, r0: int, r1: int, held):
        t = self.restype
        if t is None:
            return None
        if t in _INT64:
            v = r0 | (r1 << 32)
            return v - (1 << 64) if v >> 63 else v
        if t in _SIGNED32:
            return _signed32(r0)
        if t is ctypes.c_char_p:
            return self.lib.core.cstring(r0)
        if isinstance(t, type) and issubclass(t, ctypes._Pointer):
            target = t._type_
            for addr, obj, size in held:  # a pointer into one of the caller's records
                if addr <= r0 < addr + size:
                    return ctypes.pointer(target.from_address(ctypes.addressof(obj) + r0 - addr))
            rec = target.from_buffer_copy(self.lib.core.read(r0, ctypes.sizeof(target)))
            return ctypes.pointer(rec)
        return r0 & 0xFFFF_FFFF if t in (ctypes.c_uint32, ctypes.c_size_t) else r0


class PilLib:
    """`bindings.CLib`'s attributes on an emulated core (see the module docstring)."""

    def __init__(self, elf: Path, core: str, expect_sha256: str | None = None, count: str = "block") -> None:
        self.core = Core(elf, core, count)
        self.name = CORE_NAMES[core]
        self.stats: dict[str, CallStats] = {}
        self.last: tuple[str, int, int] | None = None
        for name, (res, args) in {**_API, **_SHIM}.items():
            if name in _SHIM and name.startswith("ddt_test_fault"):
                continue  # the sanitizer probes: host only
            setattr(self, name[4:], _PilFunction(self, name, res, args))
        self.has_shim = True
        c_layout = tuple(self.test_layout(i) for i in range(len(_LAYOUT)))
        if c_layout != _LAYOUT:
            raise PilError(f"struct layouts differ between the {self.name} {c_layout} and ctypes {_LAYOUT}")
        self.sha256 = self.params_sha256().decode()
        if expect_sha256 is not None and self.sha256 != expect_sha256:
            raise PilError(f"{elf} was built from parameters {self.sha256[:12]}..., not {expect_sha256[:12]}...")
        self.reset_stats()

    def reset_stats(self) -> None:
        for s in self.stats.values():
            s.calls = s.instructions = s.worst = s.best = s.stack = 0
