"""Small tasks with known solutions behind the `VecEnv` protocol, for testing and benchmarking the learner.

`PendulumEnv`: a torque-limited pendulum simulated by MuJoCo (MJCF built in code): a 1 kg point mass on a
massless 1 m rod, gravity 10 m/s², torque limited to ±2 N·m (so it holds at most asin(0.2) ≈ 0.2 rad off
upright statically). Steps of 0.05 s; theta = 0 is upright. Two tasks:

- ``balance`` (the test task): start within ±0.15 rad / ±0.3 rad/s of upright; the episode *terminates*
  (no bootstrap) when |theta| > 0.8 rad and is *truncated* after ``episode_steps``. Reward per step
  ``1 - theta² - 0.1 theta_dot² - 0.001 u²``. Known solution: any stabilizing PD law keeps it up, return
  ≈ ``episode_steps``; doing nothing falls within about a second (return ≈ 20).
- ``swingup`` (the classic): start anywhere, truncation only, reward ``-(theta² + 0.1 theta_dot² + 0.001
  u²)``; the solution pumps energy in a few swings and then balances.

The actor sees ``(cos theta, sin theta, theta_dot)``; the critic additionally the wrapped angle itself
(an asymmetric, privileged observation).
"""

from __future__ import annotations

import mujoco
import numpy as np

from ddc.trainer.vecenv import F32, StepResult

PENDULUM_XML = """
<mujoco model="pendulum">
  <option timestep="{dt}" gravity="0 0 -10" integrator="RK4"/>
  <worldbody>
    <body name="pole" pos="0 0 0">
      <joint name="hinge" type="hinge" axis="0 1 0" damping="0"/>
      <geom type="capsule" fromto="0 0 0 0 0 1" size="0.02" mass="0"/>
      <geom type="sphere" pos="0 0 1" size="0.05" mass="1"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="hinge" gear="1" ctrllimited="true" ctrlrange="-{max_torque} {max_torque}"/>
  </actuator>
</mujoco>
"""

MAX_TORQUE = 2.0
"""Torque limit (N·m): the natural action bound of the pendulum (``--sac.action-bound 2``)."""


def _wrap(theta: np.ndarray) -> np.ndarray:
    return np.asarray((theta + np.pi) % (2 * np.pi) - np.pi)


class PendulumEnv:
    """K MuJoCo pendulums stepped together (a `VecEnv`); see the module docstring."""

    obs_dim = 3
    critic_dim = 4
    action_dim = 1

    FALL_ANGLE = 0.8
    """``balance``: |theta| beyond this (rad) terminates the episode."""

    def __init__(self, num_envs: int = 16, *, task: str = "balance", episode_steps: int = 100,
                 frame_skip: int = 5, physics_dt: float = 0.01) -> None:
        if num_envs < 1 or episode_steps < 1 or frame_skip < 1:
            raise ValueError("num_envs, episode_steps and frame_skip must be >= 1")
        if task not in ("balance", "swingup"):
            raise ValueError(f"task must be 'balance' or 'swingup', got {task!r}")
        self.task = task
        self.num_envs = num_envs
        self.episode_steps = episode_steps
        self.frame_skip = frame_skip
        self.model = mujoco.MjModel.from_xml_string(PENDULUM_XML.format(dt=physics_dt, max_torque=MAX_TORQUE))
        self.datas = [mujoco.MjData(self.model) for _ in range(num_envs)]
        self.rng = np.random.default_rng(0)
        self.t = np.zeros(num_envs, np.int64)
        self.ep_return = np.zeros(num_envs, np.float64)

    # MuJoCo's hinge angle is measured from the rod pointing up (+z): theta = 0 is upright.
    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        theta = np.array([d.qpos[0] for d in self.datas])
        theta_dot = np.array([d.qvel[0] for d in self.datas])
        return theta, theta_dot

    def _obs(self) -> tuple[F32, F32]:
        theta, theta_dot = self._state()
        obs = np.stack([np.cos(theta), np.sin(theta), theta_dot], axis=1).astype(np.float32)
        critic = np.concatenate([obs, _wrap(theta)[:, None].astype(np.float32)], axis=1)
        return obs, critic

    def _reset_env(self, i: int) -> None:
        d = self.datas[i]
        mujoco.mj_resetData(self.model, d)
        if self.task == "balance":
            d.qpos[0] = self.rng.uniform(-0.15, 0.15)
            d.qvel[0] = self.rng.uniform(-0.3, 0.3)
        else:
            d.qpos[0] = self.rng.uniform(-np.pi, np.pi)
            d.qvel[0] = self.rng.uniform(-1.0, 1.0)
        mujoco.mj_forward(self.model, d)
        self.t[i] = 0
        self.ep_return[i] = 0.0

    def reset(self, seed: int) -> tuple[F32, F32]:
        """Seed the start-state stream and start every env's episode."""
        self.rng = np.random.default_rng(seed)
        for i in range(self.num_envs):
            self._reset_env(i)
        return self._obs()

    def step(self, actions: F32) -> StepResult:
        """Apply torques ``(K, 1)`` (clipped to ±2 N·m) for one 0.05 s step."""
        u = np.clip(np.asarray(actions, np.float64).reshape(self.num_envs), -MAX_TORQUE, MAX_TORQUE)
        theta, theta_dot = self._state()
        # reward of the state the action is taken in (as the classic task defines it)
        terms = {
            "upright": (-_wrap(theta) ** 2).astype(np.float32),
            "velocity": (-0.1 * theta_dot**2).astype(np.float32),
            "effort": (-0.001 * u**2).astype(np.float32),
        }
        if self.task == "balance":
            terms["alive"] = np.ones(self.num_envs, np.float32)
        reward = np.sum(list(terms.values()), axis=0).astype(np.float32)
        for i, d in enumerate(self.datas):
            d.ctrl[0] = u[i]
            for _ in range(self.frame_skip):
                mujoco.mj_step(self.model, d)
        self.t += 1
        self.ep_return += reward
        final_obs, final_critic = self._obs()
        if self.task == "balance":
            terminated = np.abs(_wrap(self._state()[0])) > self.FALL_ANGLE
        else:
            terminated = np.zeros(self.num_envs, bool)
        truncated = (self.t >= self.episode_steps) & ~terminated
        done = terminated | truncated
        ep_return = self.ep_return.copy()
        ep_length = self.t.astype(np.float64)
        for i in np.flatnonzero(done).tolist():
            self._reset_env(i)
        obs, critic = self._obs() if done.any() else (final_obs, final_critic)
        return StepResult(
            obs=obs, critic_obs=critic, reward=reward, terminated=terminated, truncated=truncated,
            final_obs=final_obs, final_critic_obs=final_critic, terms=terms,
            info={"episode_return": ep_return, "episode_length": ep_length},
        )

    def close(self) -> None:
        self.datas = []


def make_pendulum(num_envs: int = 16) -> PendulumEnv:
    """The balance task: ``--rollout.env ddc.trainer.tasks:make_pendulum``."""
    return PendulumEnv(num_envs, task="balance")


def make_swingup(num_envs: int = 16) -> PendulumEnv:
    """The swing-up task: ``--rollout.env ddc.trainer.tasks:make_swingup``."""
    return PendulumEnv(num_envs, task="swingup")
