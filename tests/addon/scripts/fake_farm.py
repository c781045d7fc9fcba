"""A stand-in for ``lightloop bake`` (same arguments, same progress lines) for the Bake tests.

``fake_farm.py bake ROOM --quality Q --out BUNDLE [--workers N]`` writes the toy bundle
to BUNDLE; room ``fail`` exits with status 4 after printing an error line.
"""

import argparse
import sys
import time

ap = argparse.ArgumentParser()
ap.add_argument("cmd")
ap.add_argument("room")
ap.add_argument("--quality")
ap.add_argument("--out")
ap.add_argument("--workers")
a = ap.parse_args()
assert a.cmd == "bake"
for k in range(1, 4):
    print(f"[bake] {k}/3 ({100 * k // 3:3d}%) elapsed 0:0{k} ETA 0:01  task-{k}", flush=True)
    time.sleep(0.05)
if a.room == "fail":
    print("[bake] FAILED lightmap-F02: worker crashed (log: x.log)", file=sys.stderr, flush=True)
    sys.exit(4)
from lightloop.bundle import save_bundle  # noqa: E402
from lightloop.controller.toyroom import make_toy_bundle  # noqa: E402

b = make_toy_bundle(2, 2, n_times=6, floor_res=16)
b.extra["baked_room"] = a.room
b.extra["quality"] = a.quality
save_bundle(b, a.out)
