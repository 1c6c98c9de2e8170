"""How many kernels one iteration of the lane loop runs, in the compiled program.

XLA:CPU turns each fusion of the optimised HLO into one loop kernel; what is
left unfused, and every library call (XLA's float64 `sin`/`cos` are scalar
calls per element), costs a pass over the lanes of its own. This script
compiles the lane program of a Figure 3 sweep (41 speeds, `AdaptiveStep()`,
both models), finds the `while` loop of the lanes, and counts, in its body
and in the computations the body runs (the branches of its conditionals,
nested loops), the fusions (kernels), the instructions outside any fusion
(excluding parameters, tuples, constants and bitcasts: these move no data)
and the sine/cosine instructions. `--libm` restores XLA's own sin/cos in
the vector field first (the code before `rubjax._sincos`), for comparison.

Run: python -m benchmarks.hlo_kernels [--libm] [--model torsional]
Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import re
import sys

FREE = ("parameter", "tuple", "get-tuple-element", "constant", "bitcast")


def _computations(text: str) -> dict[str, list[str]]:
    """Computation name -> its instruction lines, from HLO text."""
    comps, name = {}, None
    for line in text.splitlines():
        head = re.match(r"^(?:ENTRY )?%?([\w.\-]+) .*\{$", line)
        if head:
            name = head.group(1)
            comps[name] = []
        elif line.strip() == "}":
            name = None
        elif name is not None:
            comps[name].append(line.strip())
    return comps


def _called(line: str) -> list[str]:
    """Computations an (unfused) instruction runs: loop bodies and branches."""
    out = []
    for key in ("body", "condition", "true_computation", "false_computation"):
        out += re.findall(rf"{key}=%?([\w.\-]+)", line)
    for group in re.findall(r"branch_computations=\{([^}]*)\}", line):
        out += [g.strip().lstrip("%") for g in group.split(",")]
    return out


def _opcode(line: str) -> str | None:
    m = re.match(r"^(?:ROOT )?%?[\w.\-]+ = [^ ]+(?: [^ ]+)*? ([a-z\-]+)\(", line)
    return m.group(1) if m else None


def count(text: str) -> dict:
    comps = _computations(text)
    lines = [line for body in comps.values() for line in body]
    bodies = [
        b for line in lines for b in re.findall(r"while\(.*body=%?([\w.\-]+)", line)
    ]
    # The lanes' loop: the while body with the most instructions.
    body = max(bodies, key=lambda b: len(comps.get(b, [])))
    seen, todo = set(), [body]
    fusions = unfused = trig = 0
    per = {}
    while todo:
        name = todo.pop()
        if name in seen or name not in comps:
            continue
        seen.add(name)
        ops = [_opcode(line) for line in comps[name]]
        per[name] = sum(op == "fusion" for op in ops)
        fusions += per[name]
        unfused += sum(bool(op) and op != "fusion" and op not in FREE for op in ops)
        trig += sum(op in ("sine", "cosine") for op in ops)
        todo += [c for line in comps[name] for c in _called(line)]
    fused_trig = sum(
        1
        for lines in comps.values()
        for line in lines
        if _opcode(line) in ("sine", "cosine")
    )
    return dict(
        loop_body=body,
        computations_in_iteration=len(seen),
        kernels=fusions,
        kernels_in_body=per[body],
        kernels_per_branch=sorted(v for k, v in per.items() if k != body),
        unfused_instructions=unfused,
        sin_cos_unfused=trig,
        sin_cos_anywhere=fused_trig,
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--libm", action="store_true", help="XLA's own sin/cos")
    ap.add_argument("--model", default="torsional", choices=("lateral", "torsional"))
    args = ap.parse_args(argv)
    import jax.numpy as jnp
    import numpy as np

    import rubjax as rj
    import rubjax._lanes as lanes
    import rubjax._vector_field as vf

    if args.libm:
        vf.sincos = lambda x: (jnp.sin(x), jnp.cos(x))
    texts = []
    orig = lanes._run_segments

    def capture(fn, prog, data, ln, bufs, n_points, seg, expected, on_segment):
        texts.append(fn.lower(prog, data, ln, bufs, np.int32(seg)).compile().as_text())
        return orig(fn, prog, data, ln, bufs, n_points, seg, expected, on_segment)

    lanes._run_segments = capture
    p = rj.Params()
    s = np.asarray(p.speed_ratio(np.arange(4.0, 411.0, 10)))
    rj.sweep(p, over={"s": s}, model=args.model, n_rev=2, n_keep=1, progress=False)
    print(json.dumps(dict(model=args.model, libm=args.libm, **count(texts[0]))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
