"""``lightloop validate --out DIR [--quality draft|final] [--only a,b]``.

Runs the physical validation cases (``farm/validation``), prints every comparison (ours,
reference, ratio, tolerance) and writes ``DIR/validation.md`` with plots, sample counts and
times. Exit status 0 when every row is within tolerance, 1 otherwise.
"""

from __future__ import annotations

import sys
import time

from ...bundle.outputs import claim_folder
from .cases import CASES, QUALITIES



def add_commands(subparsers) -> None:
    p = subparsers.add_parser(
        "validate",
        help="check the bakes against closed forms and Radiance, the sun against SPA",
        description="Physical validation: direct light, sun, interreflection, daylight and "
                    "solar position against closed forms, Radiance and pvlib's SPA. "
                    "Writes validation.md and plots to --out.")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for validation.md + plots")
    p.add_argument("--quality", choices=QUALITIES, default="draft",
                   help="draft: what CI runs (~1-3 min, tolerances from measured noise); "
                        "final: the acceptance numbers (slow: minutes per case)")
    p.add_argument("--only", metavar="CASES", default="",
                   help=f"comma-separated subset of: {', '.join(CASES)}")
    p.add_argument("--seed", type=int, default=0, help="Cycles/Radiance sampling seed")
    p.add_argument("--force", action="store_true",
                   help="write into an --out folder that holds files lightloop did not write")
    p.set_defaults(func=run)


def run(args) -> int:
    from .cases import parse_only, run_cases
    from .report import write_report

    names = parse_only(args.only)
    # --out: absent, empty or an earlier validation's folder; writable (checked before the cases run)
    claim = claim_folder(args.out, command="validate", marker="validation.md", force=args.force)
    t0 = time.perf_counter()
    results = run_cases(names, args.quality, seed=args.seed,
                        progress=lambda s: print(f"validate: {s}", file=sys.stderr, flush=True))
    total = time.perf_counter() - t0
    for r in results:
        print(r.summary())
    with claim:
        path = write_report(results, args.out, quality=args.quality, total_seconds=total)
    ok = all(r.passed for r in results)
    print(f"validate: {'PASS' if ok else 'FAIL'}; report {path}", file=sys.stderr)
    return 0 if ok else 1
