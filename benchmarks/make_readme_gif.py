"""Regenerate the README's first picture, ``docs/media/formation.gif`` (maintainers only).

    python benchmarks/make_readme_gif.py            # writes docs/media/formation.gif
    python benchmarks/make_readme_gif.py --out /tmp/formation.gif

Two clips of the recommended controller (``nn_rise``, variant ``stabilised_high_gain``),
seed 0, drawn from the recorded episodes by :class:`rise_formation_env.report.rendering.FormationAnimator`
(nothing is re-simulated for the frames):

1. Scenario I (``paper_scenario1``: noise and disturbances on): the 90 degree right turn
   of the virtual reference (22 s to 26 s), camera following the wedge;
2. Scenario II (``paper_scenario2``: static and moving obstacles): the followers swerve
   round the obstacles and settle back, at twice real time.

The file must stay at most 2 MB (checked here).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

import rise_formation_env as rfe
from rise_formation_env.report.rendering import FormationAnimator, frame_times, sample_episode, scene_of

CONTROLLER, VARIANT, SEED = "nn_rise", "stabilised_high_gain", 0
#: (scenario, first s, last s, speed, caption)
CLIPS = (
    ("paper_scenario1", 20.5, 28.5, 1.0, "Scenario I: the 90 deg turn"),
    ("paper_scenario2", 3.0, 16.0, 2.0, "Scenario II: obstacles (2x speed)"),
)
MAX_BYTES = 2 * 1024 * 1024


def main(argv=None) -> int:
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=os.path.join(here, "..", "docs", "media", "formation.gif"))
    ap.add_argument("--fps", type=float, default=10.0)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=360)
    args = ap.parse_args(argv)
    from PIL import Image

    t0 = time.perf_counter()
    rgb = []
    for scenario, a, b, speed, caption in CLIPS:
        res = rfe.evaluate(CONTROLLER, scenario, [SEED], VARIANT, pose_stride=1)
        h = res.histories[0]
        fr = sample_episode(h, scene_of(scenario), frame_times(h, args.fps, speed, a, b))
        anim = FormationAnimator(fr, width=args.width, height=args.height, camera="follow",
                                 title=f"{caption}\n{CONTROLLER} [{VARIANT}]")
        for k in range(len(fr)):
            anim.draw(k)
            rgb.append(anim.rgb())
        print(f"{scenario}: {len(fr)} frames, t = {a:g}-{b:g} s at {speed:g}x", file=sys.stderr)
    # one palette for every frame (from every 8th frame): the GIF encoder then stores only what changed
    palette = Image.fromarray(np.concatenate(rgb[::8], axis=0)).quantize(colors=128, method=Image.Quantize.MEDIANCUT)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in rgb]
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    images[0].save(args.out, save_all=True, append_images=images[1:], duration=int(round(1000 / args.fps)),
                   loop=0, optimize=True)
    size = os.path.getsize(args.out)
    print(f"wrote {args.out}: {len(images)} frames, {args.width}x{args.height}, {size / 1e6:.2f} MB "
          f"in {time.perf_counter() - t0:.0f} s")
    if size > MAX_BYTES:
        print(f"error: {args.out} is larger than 2 MB; lower --fps or the size", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
