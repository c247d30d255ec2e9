"""The Gymnasium environment ``alhat_mj/ParafoilALHAT-v0`` (registered on ``import alhat_mj``).

Description
    A parafoil glides down over ellipse hazards (paper section III); land the payload clear of
    them, seeing only a down-looking camera.  A thin wrapper of the dm_control task
    ``alhat_mj.suite.load("parafoil", "alhat")``.

Action Space
    ``Box(0, 1, (2,), float32)``:

    | index | actuator      | meaning                          | unit |
    |-------|---------------|----------------------------------|------|
    | 0     | `brake_left`  | commanded left brake deflection  | [-] in [0, 1] |
    | 1     | `brake_right` | commanded right brake deflection | [-] in [0, 1] |

    Out-of-range values are clipped (counted in ``info["clipped_actions"]``); non-finite values
    raise ``ValueError``.

Observation Space
    ``Box(0, 255, (4, 64, 64), uint8)``: the last 4 eq. 16 frames, channel first; 1 on free
    ground, ceil(255 (1 - eta h/h0)) on hazards; row 0 is ahead of the canopy.

Rewards
    ``shaping`` (eq. 20, the logistic of the weighted hazard measure ``r_bar``) plus ``penalty``
    (eq. 22: r_fail for a hazard landing, which then replaces the shaping; r_fail/10 for a flip
    or leaving the world).  Both terms are in ``info``; reward = shaping + penalty.

Starting State
    Paper Table 1: C at 100–150 m over (x, y) in +-150 m, heading at the world centre
    +-2.5 deg, trim glide velocity relative to the air (plus the wind at the start; task
    parameter ``initial_velocity``) plus U(0, 0.1) m/s, roll/pitch +-1 deg, zero rates; a new
    hazard field every episode.

Episode End
    Terminated on ``outcome`` = ``safe_landing`` / ``hazard_landing`` (payload reaches the
    ground), ``flipped`` (canopy roll or pitch beyond 60 deg), ``out_of_bounds``; truncated on
    ``time_limit`` (90 s).  ``step`` before the first ``reset`` or after the episode ended
    raises ``gymnasium.error.ResetNeeded`` (the env does not start an unseeded episode itself).
    The last step's ``info["is_success"]`` is whether the payload landed safely (what
    stable-baselines3's ``Monitor`` and ``EvalCallback`` log as the success rate).

Arguments
    Any ``alhat_mj.task.TaskConfig`` field as a keyword of ``gymnasium.make``, plus
    ``render_mode="rgb_array"`` and ``render_size=(height, width)`` of the chase view.
    ``condition`` ("calm", "breezy", "windy") sets the wind, turbulence and aerodynamic
    randomisation; ``alhat_mj/ParafoilALHATBreezy-v0`` and ``alhat_mj/ParafoilALHATWindy-v0``
    are the same env with that condition.  ``info`` holds the episode's ``wind_speed`` [m/s]
    and ``wind_direction`` [deg].

Version History
    v0: first version (the wind conditions were added without changing calm episodes).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from .config import OBSERVATION_KEY

__all__ = ["ParafoilALHATEnv", "ENV_ID", "ENV_IDS"]

ENV_ID = "alhat_mj/ParafoilALHAT-v0"
#: every registered id and its condition (``TaskConfig.condition``)
ENV_IDS = {ENV_ID: "calm", "alhat_mj/ParafoilALHATBreezy-v0": "breezy",
           "alhat_mj/ParafoilALHATWindy-v0": "windy"}


class ParafoilALHATEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, render_size: tuple[int, int] = (480, 640),
                 **task_kwargs):
        from . import suite
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, "
                             f"got {render_mode!r}")
        self.render_mode = render_mode
        self.render_size = tuple(render_size)
        self._env = suite.load("parafoil", "alhat", task_kwargs=task_kwargs)
        self.task = self._env.task
        self.physics = self._env.physics
        cfg = self.task.config
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / cfg.control_timestep)))
        rows, cols = cfg.image_size
        self.observation_space = gym.spaces.Box(0, 255, (cfg.frame_stack, rows, cols), np.uint8)
        self.action_space = gym.spaces.Box(0.0, 1.0, (2,), np.float32)
        self._chase = None
        self._seeded = False
        self._needs_reset = True

    def _info(self) -> dict:
        return dict(self.task.info)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None or not self._seeded:
            # the task draws hazards and initial states from its own RandomState
            self.task.seed(int(self.np_random.integers(0, 2 ** 31 - 1)) if seed is None else seed)
            self._seeded = True
        ts = self._env.reset()
        self._needs_reset = False
        return ts.observation[OBSERVATION_KEY], self._info()

    def step(self, action):
        if self._needs_reset:
            raise gym.error.ResetNeeded(
                "step() called before reset()" if not self._seeded else
                "step() called after the episode ended (terminated or truncated): call reset()")
        ts = self._env.step(np.asarray(action, dtype=np.float64))
        terminated = bool(ts.last() and ts.discount == 0.0)
        truncated = bool(ts.last() and not terminated)
        info = self._info()
        if ts.last():
            self._needs_reset = True
            info["is_success"] = info.get("outcome") == "safe_landing"
        return ts.observation[OBSERVATION_KEY], float(ts.reward), terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._chase is None:
            from .chase import ChaseCamera
            self._chase = ChaseCamera(self.physics.model.ptr, *self.render_size)
        return self._chase.render(self.physics.data.ptr, self.physics.confluence_position(),
                                  self.physics.heading())

    def close(self):
        if self._chase is not None:
            self._chase.close()
            self._chase = None
