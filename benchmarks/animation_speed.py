"""Frame rate of the video renderer: blitted, reused artists vs a full figure redraw per frame.

    python benchmarks/animation_speed.py [--frames 150]

Draws the same frames of a recorded Scenario II episode (nn_rise, stabilised_high_gain, seed 0)
with :class:`rise_formation_env.report.rendering.FormationAnimator` twice in one run: (a) ``draw(k)``
(artists updated in place, the static panel restored from a cached background, only the
moving artists re-rendered) and (b) the same updates with every artist drawn by a full ``canvas.draw()``,
which is what ``FuncAnimation.save``/``savefig`` per frame costs. Prints frames per second of both and
their ratio; encoding (ffmpeg / Pillow) is not included.
"""

from __future__ import annotations

import argparse
import time

import rise_formation_env as rfe
from rise_formation_env.report.rendering import FormationAnimator, frame_times, sample_episode, scene_of


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=150)
    args = ap.parse_args(argv)
    res = rfe.evaluate("nn_rise", "paper_scenario2", [0], "stabilised_high_gain", pose_stride=1)
    h = res.histories[0]
    fr = sample_episode(h, scene_of("paper_scenario2"), frame_times(h, 30.0, 1.0)[: args.frames])
    anim = FormationAnimator(fr, width=800, height=450, title="benchmark")
    rates = {}
    t0 = time.perf_counter()
    for k in range(len(fr)):
        anim.draw(k)
    rates["blitted"] = len(fr) / (time.perf_counter() - t0)
    # the same artists, all drawn by a full figure render (what savefig per frame does)
    moving = anim.animated_artists
    for a in moving:
        a.set_animated(False)
    t0 = time.perf_counter()
    for k in range(len(fr)):
        anim.update(k)
        anim.fig.canvas.draw()
    rates["full redraw"] = len(fr) / (time.perf_counter() - t0)
    for mode, r in rates.items():
        print(f"{mode:12s} {r:7.1f} frames/s  (800x450, {len(fr)} frames)")
    print(f"ratio        {rates['blitted'] / rates['full redraw']:7.1f}x")


if __name__ == "__main__":
    main()
