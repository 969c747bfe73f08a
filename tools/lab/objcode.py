"""What Warp's CPU compiler made of a kernel: vector width and FMA count of its hot loop, read
from the object file in Warp's kernel cache (``objdump -d``; x86-64).

Counts taken from code do not depend on the load of the machine, unlike timings: they
prove that a loop is packed (``zmm`` = 512 bits, ``ymm`` = 256, ``xmm`` = 128 or one
scalar lane for ``…ss``/``…sd``) and contracted (``vfmadd…``: two flops per lane).

The hot loop of a kernel is the innermost loop (a backward branch with no other backward
branch inside it) holding the most floating-point arithmetic instructions.  Its
*flop capacity* is Σ lanes × (2 for an FMA, 1 otherwise) over those instructions: the
most flops one pass can perform.  Selects, compares, shuffles and moves are not
arithmetic and count for nothing; divisions and square roots count as one flop a lane.
"""

from __future__ import annotations

import dataclasses
import glob
import os
import re
import shutil
import subprocess
from collections import Counter

import warp as wp

# vfmadd132ps, vfnmsub231sd, vfmaddsub213pd, vaddps, vmulsd, vdivph, ... (AVX/AVX-512 forms)
_ARITH = re.compile(r"^v(?P<op>f(?:n)?m(?:add|sub)(?:sub|add)?(?:132|213|231)|add|sub|mul|div|sqrt)(?P<form>[ps])(?P<type>[shd])$")
_LINE = re.compile(r"^\s*(?P<addr>[0-9a-f]+):\s+(?P<mnem>[a-z][\w.]*)\s*(?P<ops>.*)$")
_FUNC = re.compile(r"^[0-9a-f]+ <(?P<name>[^>]+)>:$")
_JUMP = re.compile(r"^j(?!mp)[a-z]+$")
_BITS = {"z": 512, "y": 256, "x": 128}
_TYPE_BITS = {"s": 32, "d": 64, "h": 16}


class ObjdumpMissing(RuntimeError):
    """No disassembler (binutils ``objdump`` or ``llvm-objdump``) on this machine."""


@dataclasses.dataclass(frozen=True)
class Insn:
    addr: int
    mnem: str
    ops: str
    function: str


def object_file(kernel) -> str | None:
    """The compiled CPU object (.o) of a loaded kernel's module, from Warp's cache."""
    mid = kernel.module.get_module_identifier()
    paths = sorted(glob.glob(os.path.join(wp.config.kernel_cache_dir, mid, "*.o")))
    return paths[0] if paths else None


def disassembler() -> str | None:
    """Path of objdump (binutils) or llvm-objdump, None when there is neither."""
    return shutil.which("objdump") or shutil.which("llvm-objdump")


def _objdump_text(path: str) -> str:
    tool = disassembler()
    if tool is None:
        raise ObjdumpMissing("no objdump (binutils) or llvm-objdump on this machine")
    return subprocess.run([tool, "-d", "--no-show-raw-insn", path], capture_output=True, text=True, check=True).stdout


def disassemble(path: str) -> list[Insn]:
    """The instructions of an object file, each with the function it belongs to."""
    insns, func = [], ""
    for ln in _objdump_text(path).splitlines():
        fm = _FUNC.match(ln)
        if fm:
            func = fm.group("name")
            continue
        m = _LINE.match(ln)
        if m:
            insns.append(Insn(int(m.group("addr"), 16), m.group("mnem"), m.group("ops").split("#")[0].strip(), func))
    return insns


def arith(insn: Insn) -> tuple[str, int, int] | None:
    """``(kind, lanes, flops)`` of a floating-point arithmetic instruction, else None.
    kind: ``fma``, ``add`` (add/sub), ``mul``, ``div`` (div/sqrt)."""
    m = _ARITH.match(insn.mnem)
    if m is None:
        return None
    op = m.group("op")
    kind = "fma" if op.startswith("f") else {"add": "add", "sub": "add", "mul": "mul"}.get(op, "div")
    lanes = 1
    if m.group("form") == "p":
        regs = re.findall(r"%([xyz])mm\d+", insn.ops)
        bits = _BITS[regs[-1]] if regs else 128
        lanes = bits // _TYPE_BITS[m.group("type")]
    return kind, lanes, lanes * (2 if kind == "fma" else 1)


def _loops(insns: list[Insn]) -> list[tuple[int, int]]:
    """(first, last) index ranges of the backward branches within one function."""
    index = {ins.addr: i for i, ins in enumerate(insns)}
    loops = []
    for i, ins in enumerate(insns):
        if _JUMP.match(ins.mnem):
            t = re.match(r"([0-9a-f]+)\b", ins.ops)
            if t:
                j = index.get(int(t.group(1), 16))
                if j is not None and j <= i and insns[j].function == ins.function:
                    loops.append((j, i))
    return loops


def hot_loop(insns: list[Insn]) -> dict | None:
    """Counts of the innermost loop with the most floating-point arithmetic (see module doc)."""
    loops = _loops(insns)
    inner = [(a, b) for a, b in loops if not any(a <= c and d <= b and (c, d) != (a, b) for c, d in loops)]
    best = None
    for a, b in inner:
        found = [(insns[k], arith(insns[k])) for k in range(a, b + 1)]
        found = [(ins, x) for ins, x in found if x]
        if found and (best is None or len(found) > len(best[2])):
            best = (a, b, found)
    if best is None:
        return None
    a, b, found = best
    by_kind: dict[str, Counter] = {}
    for _, (kind, lanes, _f) in found:
        by_kind.setdefault(kind, Counter())[lanes] += 1
    return {
        "function": insns[a].function,
        "instructions": b - a + 1,
        "arith": len(found),
        "by_kind_lanes": {k: dict(sorted(v.items())) for k, v in sorted(by_kind.items())},
        "fma": sum(by_kind.get("fma", Counter()).values()),
        # distinct destination registers of the FMAs: independent chains (1: one dependent chain)
        "fma_destinations": len({ins.ops.split(",")[-1].split("{")[0].strip() for ins, (k, _l, _f) in found if k == "fma"}),
        "max_lanes": max(lanes for _, (_k, lanes, _f) in found),
        "flop_capacity": sum(f for _, (_k, _l, f) in found),
        "widths_bits": dict(sorted(Counter(_width_bits(ins) for ins, _ in found).items())),
    }


def _width_bits(insn: Insn) -> int:
    m = _ARITH.match(insn.mnem)
    if m.group("form") == "s":
        return _TYPE_BITS[m.group("type")]
    regs = re.findall(r"%([xyz])mm\d+", insn.ops)
    return _BITS[regs[-1]] if regs else 128


def kernel_hot_loop(kernel) -> dict | None:
    """:func:`hot_loop` of a loaded CPU kernel's object file, or None when it is not cached."""
    path = object_file(kernel)
    return hot_loop(disassemble(path)) if path else None
