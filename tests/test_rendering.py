"""Episode recording, composed video frames, MP4 output and episode plots (small and short)."""

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image

import alhat_mj  # noqa: F401  (registers the env id)
from alhat_mj import plots, rendering
from alhat_mj.task.envs import ENV_ID

FAST = dict(image_size=(32, 32), observation_backend="analytic")
RENDER = (96, 128)
STEPS = 30


class ConstantBrakes:
    name = "constant"

    def __init__(self, left=0.0, right=0.1):
        self.brakes = np.array([left, right], np.float32)
        self.resets = 0

    def reset(self, env):
        self.resets += 1

    def act(self, obs, env):
        return self.brakes


@pytest.fixture(scope="module")
def short():
    env = gym.make(ENV_ID, render_mode="rgb_array", render_size=RENDER, **FAST)
    policy = ConstantBrakes()
    rec = rendering.record_episode(env, policy, seed=3, max_steps=STEPS)
    env.close()
    assert policy.resets == 1
    return rec


@pytest.fixture(scope="module")
def landed():
    env = gym.make(ENV_ID, **FAST)
    rec = rendering.record_episode(env, ConstantBrakes(), seed=0, video=False)
    env.close()
    return rec


def test_record_episode_lengths(short):
    n = STEPS + 1
    assert short.n_steps == STEPS
    assert short.times.shape == (n,) and short.heading.shape == (n,)
    assert short.confluence.shape == (n, 3) and short.payload.shape == (n, 3)
    assert short.brakes.shape == (n, 2) and short.actions.shape == (STEPS, 2)
    assert short.rewards.shape == (STEPS,)
    assert short.observations.shape == (n, 4, 32, 32) and short.observations.dtype == np.uint8
    assert short.frames.shape == (n, *RENDER, 3) and short.frames.dtype == np.uint8
    np.testing.assert_allclose(short.times, 0.1 * np.arange(n), atol=1e-9)
    assert np.all(np.diff(short.confluence[:, 2]) < 0)          # gliding down
    assert short.episode_return == pytest.approx(short.rewards.sum())
    assert short.outcome is None and not (short.terminated or short.truncated)
    assert short.world_half_extent == 250.0 and len(short.hazards) == 75
    assert short.frames.std() > 5


def test_full_episode_ends_with_a_landing(landed):
    assert landed.frames is None
    assert landed.terminated and landed.outcome in ("safe_landing", "hazard_landing")
    td = landed.touchdown_position
    inside = landed.hazards.contains(np.array([td]))[0]
    assert inside == (landed.outcome == "hazard_landing")
    assert landed.outcome_text().startswith(landed.outcome.replace("_", " ").upper())


def test_video_needs_rgb_array_env():
    env = gym.make(ENV_ID, **FAST)
    with pytest.raises(ValueError, match="render_mode"):
        rendering.record_episode(env, ConstantBrakes(), seed=0, max_steps=1)
    env.close()


def test_compose_frame_even_and_shows_stack():
    chase = np.full((95, 127, 3), 200, np.uint8)
    levels = (40, 90, 140, 250)
    stack = np.stack([np.full((32, 32), v, np.uint8) for v in levels])
    out = rendering.compose_frame(chase, stack, ["t = 1.0 s", "altitude 99.0 m"])
    h, w, c = out.shape
    assert c == 3 and out.dtype == np.uint8 and h % 2 == 0 and w % 2 == 0
    assert h >= 95 and w > 127 + 16
    panel = out[:95, 127:]
    for v in levels:                                   # every frame of the stack is drawn
        assert np.sum(np.all(panel == v, axis=-1)) >= 10 * 10   # tiles of ~12 px here
    assert np.all(out[80:95, 100:127] == 200)           # the chase view is kept
    assert not np.all(out[:20, :60] == 200)             # text overlay


def test_write_video_frame_count(short, tmp_path):
    import imageio
    path = rendering.write_video(short, tmp_path / "sub" / "episode.mp4")
    assert path.exists() and path.stat().st_size > 0
    hold = rendering.hold_frame_count(10.0)
    assert hold == 15
    reader = imageio.get_reader(path, format="ffmpeg")
    try:
        frames = [f for f in reader]
    finally:
        reader.close()
    assert len(frames) == STEPS + 1 + hold
    expected = rendering.compose_frame(short.frames[0], short.observations[0], ["x"]).shape
    assert frames[0].shape == expected


def test_gif_and_unknown_video_formats(short, tmp_path):
    gif = rendering.write_video(short, tmp_path / "episode.gif")
    assert gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    with pytest.raises(ValueError, match=r"'.*x\.webm': the suffix must be one of \['\.gif', "
                                         r"'\.mp4'\]"):
        rendering.write_video(short, tmp_path / "x.webm")
    assert list(tmp_path.iterdir()) == [gif]          # no partial or empty file left


def test_write_video_without_frames_is_clear_error(landed, tmp_path):
    with pytest.raises(ValueError, match="no video frames"):
        rendering.write_video(landed, tmp_path / "x.mp4")


def test_hazard_polygons_match_the_field(landed):
    W = landed.world_half_extent
    polys = plots._ellipse_polygons(landed.hazards, (-W, -W), (W, W))
    assert len(polys) == len(landed.hazards)
    for poly, centre in zip(polys, landed.hazards.centers):
        inner = poly[np.all(np.abs(poly) < W - 1e-6, axis=1)]       # not on the world edge
        if len(inner):
            assert landed.hazards.contains(centre + 0.98 * (inner - centre)).all()
        assert np.all(np.abs(poly) <= W + 1e-9)


def _check_png(path):
    assert path.exists() and path.stat().st_size > 0
    img = np.asarray(Image.open(path).convert("RGB"))
    assert img.shape[0] > 100 and img.shape[1] > 100 and img.std() > 5


def test_plot_episode_and_episodes(landed, short, tmp_path):
    _check_png(plots.plot_episode(landed, tmp_path / "plots" / "episode.png"))
    _check_png(plots.plot_episodes([landed, short], tmp_path / "grid.png"))


def test_recipe_comparison_from_archived_curves(tmp_path):
    from alhat_mj.results import archive_curve, compare_recipes, plot_curve, recipe_curves
    run = tmp_path / "run"
    run.mkdir()
    (run / "curve.csv").write_text(
        "decisions,env_steps,wall_s,safe_landing,safe_low,safe_high,mean_return\n"
        "10,20,1.0,0.5,0.3,0.7,-5\n20,40,2.0,0.75,0.5,0.9,-1\n30,60,3.0,0.6,0.4,0.8,-2\n"
    )
    (run / "config.json").write_text(
        '{"action_repeat": 2, "eval_episodes": 7, "demo_policy": "straight", "demo_episodes": 3}'
    )
    archive_curve(run, "variant", tmp_path / "curves")
    recipes = recipe_curves(tmp_path / "curves")
    assert list(recipes) == ["variant"]
    table = compare_recipes(recipes)
    assert (
        "| variant (action repeat 2, demonstrations: 3 x straight, BC weight 0) | 7 | 60 | 75 (40)"
        " | 60-75 | 60 |" in table
    )                                   # demonstrations without the BC term: weight 0 said
    (run / "config.json").write_text(
        '{"eval_episodes": 7, "demo_policy": "straight", "demo_episodes": 3, "bc_weight": 0.25,'
        ' "demo_rescues": "r.npz"}')
    archive_curve(run, "held", tmp_path / "curves")
    assert ("| held (action repeat ?, demonstrations: 3 x straight, BC weight 0.25, rescue "
            "flights added) | 7 |"
            in compare_recipes(recipe_curves(tmp_path / "curves")))
    png = plot_curve(run / "curve.csv", tmp_path / "c.png", {"variant": recipes["variant"][0]})
    assert png.stat().st_size > 1000
    (run / "config.json").write_text('{"action_repeat": 2, "eval_episodes": 7, "seed": 3}')
    archive_curve(run, "seeded", tmp_path / "curves")
    assert "| seeded (action repeat 2, seed 3) | 7 |" in compare_recipes(
        recipe_curves(tmp_path / "curves")
    )
    (run / "config.json").write_text('{"action_repeat": 2, "eval_episodes": 7, "gamma": 0.995}')
    archive_curve(run, "horizon", tmp_path / "curves")
    assert "| horizon (action repeat 2, discount 0.995 per decision) | 7 |" in compare_recipes(
        recipe_curves(tmp_path / "curves")
    )
    (run / "config.json").write_text(
        '{"action_repeat": 2, "eval_episodes": 7, "n_steps": 10, "geometry_weight": 0.5}')
    archive_curve(run, "returns", tmp_path / "curves")
    assert ("| returns (action repeat 2, 10-step returns, geometry loss weight 0.5) | 7 |"
            in compare_recipes(recipe_curves(tmp_path / "curves")))
    (run / "config.json").write_text(
        '{"action_repeat": 2, "eval_episodes": 7, "batch_size": 256, "gradient_steps": 2,'
        ' "learning_rate": 0.0003}')                        # the base recipe's rate: not named
    archive_curve(run, "compute", tmp_path / "curves")
    assert ("| compute (action repeat 2, batches of 256, 2 gradient steps per update) | 7 |"
            in compare_recipes(recipe_curves(tmp_path / "curves")))
    (run / "config.json").write_text(
        '{"action_repeat": 2, "eval_episodes": 7, "env": {"touchdown_margin": 10.0}}')
    archive_curve(run, "margin", tmp_path / "curves")
    assert "| margin (action repeat 2, touchdown margin 10 m) | 7 |" in compare_recipes(
        recipe_curves(tmp_path / "curves")
    )
    (run / "config.json").write_text('{"action_repeat": 2, "eval_episodes": 7, "env": '
                                     '{"mask_shape": "forward", "tailwind_penalty": 20.0, '
                                     '"camera_pitch": 15.0}}')
    archive_curve(run, "air", tmp_path / "curves")
    assert ("| air (action repeat 2, forward reward mask, camera tilt 15°, tailwind charged 20 "
            "per m/s) | 7 |" in compare_recipes(recipe_curves(tmp_path / "curves")))
    (run / "config.json").write_text('{"action_repeat": 2, "eval_episodes": 7, "env": '
                                     '{"condition": "windy", "calm_fraction": 0.5, '
                                     '"turbulence_w20": ["light", "severe"]}}')
    archive_curve(run, "gusts", tmp_path / "curves")
    assert ("| gusts (action repeat 2, trained windy with 50 % of episodes calm, turbulence W20 "
            "drawn in light-severe) | 7 |" in compare_recipes(recipe_curves(tmp_path / "curves")))
    (run / "config.json").write_text(
        '{"action_repeat": 2, "eval_episodes": 7, "env": {"fovy": 120.0, "edge_visible": true, '
        '"edge_in_reward": false, "steering_penalty": 1.0}}')
    archive_curve(run, "edge", tmp_path / "curves")
    assert ("| edge (action repeat 2, 120° camera, world edge visible (not in the reward), "
            "flips and exits cost 1 r_fail) | 7 |") in compare_recipes(
        recipe_curves(tmp_path / "curves"))
    with pytest.raises(ValueError, match="no curve.csv"):
        archive_curve(tmp_path, "x", tmp_path / "curves")


def test_the_episode_map_shows_the_mean_wind():
    """An arrow the way the mean wind blows (10 m per m/s) with its speed, none in calm air."""
    import math
    from types import SimpleNamespace

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from alhat_mj.plots import _draw_wind
    fig, ax = plt.subplots()
    _draw_wind(ax, SimpleNamespace(info={"wind_speed": 3.0, "wind_direction": 90.0}), 250.0)
    (arrow,) = [c for c in ax.get_children() if type(c).__name__ == "Annotation"]
    (x0, y0), (x1, y1) = arrow.xyann, arrow.xy
    assert math.isclose(x1 - x0, 0.0, abs_tol=1e-9) and math.isclose(y1 - y0, 30.0)
    assert [t.get_text() for t in ax.texts if t is not arrow] == ["wind 3.0 m/s"]
    calm, ax2 = plt.subplots()
    _draw_wind(ax2, SimpleNamespace(info={"wind_speed": 0.0, "wind_direction": 0.0}), 250.0)
    assert not ax2.texts
    plt.close("all")
