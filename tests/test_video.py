"""Videos of recorded episodes (rendering.animate), the `evaluate --video` option, and the
rgb_array frames of the envs under Gymnasium's RecordVideo and a PettingZoo loop."""

from __future__ import annotations

import builtins
import glob
import sys

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env import cli
from rise_formation_env.sim.config import load_scenario
from rise_formation_env.sim.obstacles import circle_positions, compile_obstacles
from rise_formation_env.report.rendering import (
    AnimationScene,
    FormationAnimator,
    animate,
    frame_times,
    sample_episode,
)

SCEN = "paper_scenario2"  # static and moving obstacles
CYCLES = 400              # 0.4 s at 1 ms


@pytest.fixture(scope="module")
def history():
    res = rfe.evaluate("nn_rise", SCEN, [0], "stabilised_high_gain", pose_stride=1, max_cycles=CYCLES)
    return res.histories[0]


@pytest.fixture(scope="module")
def scene():
    return AnimationScene.from_config(load_scenario(SCEN, max_cycles=CYCLES))


def _expected_frames(h, fps, speed):
    """Frame k at t_0 + k speed / fps, up to the last sample; the nearest recorded sample."""
    t = h.t
    times = [t[0]]
    while times[-1] + speed / fps <= t[-1] + 1e-9:
        times.append(t[0] + len(times) * speed / fps)
    times = np.array(times)
    idx = np.array([int(np.argmin(np.abs(t - x))) for x in times])
    return times, idx


def test_gif_has_the_frame_count_and_size(history, tmp_path):
    from PIL import Image

    fps, speed = 20.0, 0.25
    out = animate(history, tmp_path / "ep.gif", SCEN, fps=fps, speed=speed, width=320, height=180)
    times, _ = _expected_frames(history, fps, speed)
    assert out.n_frames == len(times) == 33       # 0.4 s * 20 fps / 0.25 + the first frame
    np.testing.assert_allclose(out.frame_times, times, atol=1e-12)
    with Image.open(tmp_path / "ep.gif") as im:
        assert im.size == (320, 180)
        assert im.n_frames == out.n_frames


def test_mp4_has_the_frame_count_and_size(history, tmp_path):
    ffmpeg = pytest.importorskip("imageio_ffmpeg", reason="the 'video' extra (imageio-ffmpeg) is not installed")
    out = animate(history, tmp_path / "ep.mp4", SCEN, fps=25.0, speed=0.5, width=320, height=180, camera="path")
    n, _secs = ffmpeg.count_frames_and_secs(str(tmp_path / "ep.mp4"))
    assert n == out.n_frames == 21                 # 0.4 s * 25 fps / 0.5 + 1
    reader = ffmpeg.read_frames(str(tmp_path / "ep.mp4"))
    meta = next(reader)
    assert tuple(meta["size"]) == (320, 180)
    reader.close()


def test_error_panel_shows_the_metrics_time_series_at_the_frames(history, tmp_path):
    fps, speed = 30.0, 0.2
    out = animate(history, tmp_path / "p.gif", SCEN, fps=fps, speed=speed, width=256, height=144)
    _, idx = _expected_frames(history, fps, speed)
    cols = [history.robots.index(f) for f in history.followers]
    np.testing.assert_array_equal(out.sample_index, idx)
    assert out.followers == history.followers
    # the values read back from the panel's drawn lines are the recorded errors, exactly
    np.testing.assert_array_equal(out.panel_separation, history.separation_error[idx][:, cols])
    np.testing.assert_array_equal(out.panel_bearing, history.bearing_error[idx][:, cols])
    assert np.ptp(out.panel_separation) > 0        # the errors move over the clip


def test_drawn_robots_and_obstacles_follow_the_record(history, scene):
    times = frame_times(history, fps=30.0, speed=0.2)
    fr = sample_episode(history, scene, times)
    anim = FormationAnimator(fr, width=320, height=180)
    cfg = load_scenario(SCEN)
    moving = circle_positions(compile_obstacles(cfg.obstacles), times)     # (K, M, 2)
    off = cfg.robot.body_offset
    seen = []
    for k in (0, len(fr) - 1):
        anim.draw(k)
        q = history.pose[fr.pose_sample[k]]
        body = q[:, :2] - off * np.stack([np.cos(q[:, 2]), np.sin(q[:, 2])], axis=-1)
        np.testing.assert_allclose([d.center for d in anim._discs], body, atol=1e-12)
        np.testing.assert_allclose([c.center for c in anim._obstacles], moving[k], atol=1e-12)
        seen.append(np.array([c.center for c in anim._obstacles]))
        # the ghost of F1 sits at eq. (5) from L's recorded pose
        L, F1 = q[0], 1
        ghost = anim._ghosts.get_offsets()[F1]
        d = cfg.robot.front_distance
        psi = np.deg2rad(cfg.formation.bearing_deg)
        exp = [L[0] - d * np.cos(L[2]) + cfg.formation.separation * np.cos(psi + L[2]),
               L[1] - d * np.sin(L[2]) + cfg.formation.separation * np.sin(psi + L[2])]
        np.testing.assert_allclose(ghost, exp, atol=1e-9)
    moved = np.linalg.norm(seen[1] - seen[0], axis=-1)
    assert np.all(moved[:2] == 0) and np.all(moved[2:] > 0)   # static circles stay, moving ones move
    frame = anim.rgb()
    assert frame.shape == (180, 320, 3) and frame.dtype == np.uint8


def test_bad_arguments_are_named(history, tmp_path):
    with pytest.raises(ValueError, match="path"):
        animate(history, tmp_path / "x.avi", SCEN)
    with pytest.raises(ValueError, match="fps"):
        animate(history, tmp_path / "x.gif", SCEN, fps=0)
    with pytest.raises(ValueError, match="camera"):
        animate(history, tmp_path / "x.gif", SCEN, camera="orbit")
    with pytest.raises(ValueError, match="width"):
        animate(history, tmp_path / "x.gif", SCEN, width=321)


def _hide(monkeypatch, module: str) -> None:
    real = builtins.__import__

    def fake(name, *args, **kwargs):
        if name == module or name.startswith(module + "."):
            raise ImportError(f"No module named {module!r}", name=module)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake)


def test_missing_video_extra_names_it(history, tmp_path, monkeypatch, capsys):
    _hide(monkeypatch, "imageio_ffmpeg")
    with pytest.raises(ImportError, match=r'pip install "rise-formation-env\[video\]"'):
        animate(history, tmp_path / "x.mp4", SCEN)
    # the command refuses before it evaluates anything
    code = cli.main(["evaluate", "--scenario", SCEN, "--max-cycles", "10", "--video", str(tmp_path / "x.mp4"),
                     "--quiet"])
    assert code == 2
    assert 'pip install "rise-formation-env[video]"' in capsys.readouterr().err
    assert not (tmp_path / "x.mp4").exists()


def test_evaluate_video_option_writes_the_chosen_seed(tmp_path, capsys):
    out = tmp_path / "run.gif"
    code = cli.main(["evaluate", "--scenario", SCEN, "--controller", "nn_rise", "--variant", "stabilised_high_gain",
                     "--seeds", "0-1", "--max-cycles", "200", "--video", str(out), "--video-seed", "1",
                     "--fps", "10", "--speed", "0.1", "--camera", "path", "--quiet"])
    assert code == 0
    text = capsys.readouterr().out
    assert "seed 1" in text and "21 frames" in text      # 0.2 s * 10 fps / 0.1 + 1
    from PIL import Image

    with Image.open(out) as im:
        assert im.n_frames == 21
    assert cli.main(["evaluate", "--scenario", SCEN, "--seeds", "0", "--video", str(out), "--video-seed", "3"]) == 2


# ---------------------------------------------------------------------------
# rgb_array frames of the envs
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("overrides, fps", [({}, 1000.0),
                                            ({"dt": 0.002, "sim.physics_steps_per_action": 5}, 100.0)])
def test_render_fps_is_the_control_sample(overrides, fps):
    penv = rfe.parallel_env("paper_scenario1", **overrides)
    aec = rfe.env("paper_scenario1", **overrides)
    single = rfe.make_single_agent_env("paper_scenario1", **overrides)
    for e in (penv, aec, single):
        assert e.metadata["render_fps"] == pytest.approx(fps, rel=1e-12)
    assert penv.metadata["render_fps"] == pytest.approx(1.0 / (penv.dt * penv.core.substeps))
    single.close()
    penv.close()


def _moviepy_or_ffmpeg_writer(monkeypatch, ffmpeg) -> None:
    """Gymnasium's ``RecordVideo`` writes with moviepy's ``ImageSequenceClip``. The ``video`` extra
    leaves moviepy out (it pins pillow < 12); without it, the same clip is written straight with
    imageio-ffmpeg's ffmpeg (what moviepy calls too), so the env's frames still go through
    ``RecordVideo``'s triggering and collection into a real MP4."""
    try:
        import moviepy  # noqa: F401
        return
    except ImportError:
        pass
    import types

    class ImageSequenceClip:
        def __init__(self, frames, fps):
            self.frames, self.fps = list(frames), float(fps)

        def write_videofile(self, path, logger=None):
            h, w = self.frames[0].shape[:2]
            gen = ffmpeg.write_frames(path, (w, h), fps=self.fps, macro_block_size=1)
            gen.send(None)
            for f in self.frames:
                gen.send(np.ascontiguousarray(f, dtype=np.uint8))
            gen.close()

    names = ["moviepy", "moviepy.video", "moviepy.video.io", "moviepy.video.io.ImageSequenceClip"]
    mods = {n: types.ModuleType(n) for n in names}
    mods[names[-1]].ImageSequenceClip = ImageSequenceClip
    for n, m in mods.items():
        monkeypatch.setitem(sys.modules, n, m)


@pytest.mark.filterwarnings("ignore:.*(Box|spec).*:UserWarning")  # the checker's advice on spaces / gym.make
def test_record_video_writes_the_episode(tmp_path, monkeypatch):
    ffmpeg = pytest.importorskip("imageio_ffmpeg", reason="the 'video' extra (imageio-ffmpeg) is not installed")
    _moviepy_or_ffmpeg_writer(monkeypatch, ffmpeg)
    from gymnasium.wrappers import RecordVideo

    # (moviepy's ImageSequenceClip drops the last frame for some frame counts and rates through
    #  float rounding, e.g. 13 frames at 100 fps; 21 frames at 1000 fps are written whole)

    steps = 20
    folder = str(tmp_path / "videos")
    env = rfe.make_single_agent_env("paper_scenario1", render_mode="rgb_array", max_cycles=steps)
    env = RecordVideo(env, folder, episode_trigger=lambda ep: True, disable_logger=True)
    assert env.frames_per_sec == pytest.approx(1000.0)   # from render_fps: one frame per 1 ms control sample
    env.reset(seed=0)
    done = False
    n = 0
    while not done:
        _, _, term, trunc, _ = env.step(np.zeros(2, dtype=np.float32))
        n += 1
        done = term or trunc
    env.close()
    files = glob.glob(f"{folder}/*.mp4")
    from gymnasium.utils.env_checker import check_env

    import gymnasium

    checked = gymnasium.make(rfe.SINGLE_AGENT_ENV_ID, render_mode="rgb_array", max_cycles=steps)
    check_env(checked.unwrapped, skip_render_check=False)      # Gymnasium's checker, render included
    checked.close()
    assert len(files) == 1
    frames, _ = ffmpeg.count_frames_and_secs(files[0])
    assert n == steps and frames == steps + 1        # the reset frame and one per step
    meta = next(ffmpeg.read_frames(files[0]))
    assert tuple(meta["size"]) == (640, 480)


def test_pettingzoo_loop_collects_rgb_frames():
    env = rfe.parallel_env("paper_scenario1", render_mode="rgb_array", max_cycles=6,
                           **{"sim.physics_steps_per_action": 20})
    obs, infos = env.reset(seed=3)
    frames = [env.render()]
    while env.agents:
        env.step({a: np.zeros(2) for a in env.agents})
        frames.append(env.render())
    env.close()
    assert len(frames) == 7
    assert all(f.shape == (480, 640, 3) and f.dtype == np.uint8 for f in frames)
    assert np.any(frames[0] != frames[-1])             # the formation moved (0.12 s at 5 m/s)


def test_reproduce_videos_go_to_out_and_are_linked(tmp_path, capsys, monkeypatch):
    pytest.importorskip("imageio_ffmpeg", reason="the 'video' extra (imageio-ffmpeg) is not installed")
    from rise_formation_env.report import reproduce as rp
    from rise_formation_env.report.reproduce import VIDEO_RUNS

    full_plan = rp.plan
    monkeypatch.setattr(rp, "plan", lambda *a, **k: [r for r in full_plan(*a, **k) if r.key in VIDEO_RUNS])

    out, rep = tmp_path / "out", tmp_path / "docs" / "reproduction.md"
    rc = cli.main(["reproduce", "--out", str(out), "--report", str(rep), "--max-cycles", "100", "--seeds-i", "0",
                   "--seeds-ii", "0", "--workers", "1", "--quiet", "--videos"])
    assert rc == 0
    report = rep.read_text()
    assert "## Videos" in report
    for key in VIDEO_RUNS:
        mp4 = out / "videos" / (key.replace("/", "_") + ".mp4")
        assert mp4.exists() and mp4.stat().st_size > 0
        assert f"(../out/videos/{mp4.name})" in report       # relative to the report
    assert not (rep.parent / "videos").exists()               # nothing copied beside the report
