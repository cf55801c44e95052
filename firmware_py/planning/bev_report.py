"""BEV figures for reports: the planner's view of bench scenes as images, with their semantic message.

    .venv/bin/python -m firmware_py.planning.bev_report --out out/planner/bev --n 2

writes, per scenario type (merge, intersection, urban) and scene index i < n of the bench's
seeded scene set (`scene_gen.generate`, seed 2026, the bench's own scenes): `ZONE-i.png` (the BEV,
`bev.render_bev`), `ZONE-i.txt` (the semantic message the model reads and the rules' label), so
a figure and the prompt it stands for can be put side by side.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import cv2

from firmware_py.can.messages import Zone
from firmware_py.planning.bev import render_bev
from firmware_py.planning.scene_gen import generate
from firmware_py.planning.semantic import describe

ZONES = (Zone.MERGE, Zone.INTERSECTION, Zone.URBAN)
SEED = 2026


def write_figures(out_dir: Path, n: int, seed: int = SEED) -> list[Path]:
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for zone in ZONES:
        for i, item in enumerate(generate(zone, n, seed)):
            stem = out_dir / f"{zone.name.lower()}-{i}"
            png = stem.with_suffix(".png")
            if not cv2.imwrite(str(png), render_bev(item.scene)):
                raise OSError(f"could not write {png}")
            stem.with_suffix(".txt").write_text(describe(item.scene) + f"rules label: {item.label.name.lower()}\n")
            written.append(png)
    return written


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--n", type=int, default=2, help="scenes per scenario type")
    p.add_argument("--seed", type=int, default=SEED)
    args = p.parse_args(argv)
    for path in write_figures(args.out, args.n, args.seed):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
