"""``ddc bench train``: learner updates/s and env steps/s, as ratios to raw ``mj_step`` measured in the same run.

Figures:

- raw ``mj_step`` of the G1 plant (one thread): the baseline; a G1 control tick is 4 physics steps, so
  ``raw / 4`` env steps/s is what one core's physics allows;
- learner only: one update of the `cpu` preset's networks at its batch, and of the paper's networks
  (512 / 768 wide, 501 atoms) at ``--paper-batch``, with the G1's dimensions (463 / 593 / 29), from a
  filled replay;
- rollout only: env steps/s of the given VecEnv (``--env MODULE:FACTORY``, K envs, actions from the
  untrained `cpu` actor) once every clip's reference is built, and what building them cost (once per run);
- both together: the in-process loop (act, step, observe, ``updates_per_step`` updates) of the `cpu`
  preset on that env.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch

from ddc.tools.bench.model import mj_step_rate
from ddc.tools.bench.timing import per_call_seconds, table
from ddc.trainer.config import NetCfg, SacCfg, cpu_cfg


def _learner(net: NetCfg, sac: SacCfg, dims: tuple[int, int, int]) -> object:
    from ddc.trainer.sac import Learner

    sac = dataclasses.replace(sac, buffer_size=max(sac.batch_size, 4096), action_bound="1.0")
    learner = Learner(net, sac, obs_dim=dims[0], critic_dim=dims[1], action_dim=dims[2])
    rng = np.random.default_rng(0)
    n = sac.buffer_size
    learner.observe(obs=rng.normal(size=(n, dims[0])).astype(np.float32),
                    critic_obs=rng.normal(size=(n, dims[1])).astype(np.float32),
                    action=rng.uniform(-1, 1, (n, dims[2])).astype(np.float32),
                    reward=rng.normal(size=n).astype(np.float32), terminated=rng.random(n) < 0.01,
                    next_obs=rng.normal(size=(n, dims[0])).astype(np.float32),
                    next_critic_obs=rng.normal(size=(n, dims[1])).astype(np.float32))
    return learner


def update_seconds(net: NetCfg, sac: SacCfg, dims: tuple[int, int, int] = (463, 593, 29), number: int = 5) -> float:
    """Best-of seconds per learner update."""
    learner = _learner(net, sac, dims)
    learner.update()  # type: ignore[attr-defined]  # warm-up
    return per_call_seconds(learner.update, number=number, repeat=3)  # type: ignore[attr-defined]


def env_rate(env_spec: str, num_envs: int, seconds: float) -> tuple[float, int, int, float]:
    """(env steps/s, K, clips, s) of a VecEnv stepped with the untrained cpu-preset actor's actions, in
    steady state: an env with ``prepare_tracks`` (the G1 env) builds every clip's reference first — a run
    does that once, over its first episodes — and that one-off cost comes back as (clips, seconds)."""
    from ddc.trainer.rollout import make_env
    from ddc.trainer.sac import Learner

    cfg = cpu_cfg()
    env = make_env(env_spec, num_envs)
    try:
        bound = cfg.sac.action_bound if env.action_dim == 29 else "1.0"
        learner = Learner(cfg.net, dataclasses.replace(cfg.sac, buffer_size=cfg.sac.batch_size, action_bound=bound),
                          obs_dim=env.obs_dim, critic_dim=env.critic_dim, action_dim=env.action_dim)
        prepare = getattr(env, "prepare_tracks", None)
        t_prep = time.perf_counter()
        clips = int(prepare()) if prepare is not None else 0
        t_prep = time.perf_counter() - t_prep
        obs, _ = env.reset(0)
        actions = [learner.act(obs) for _ in range(4)]
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            env.step(actions[steps % 4])
            steps += 1
        return steps * env.num_envs / (time.perf_counter() - t0), env.num_envs, clips, t_prep
    finally:
        env.close()


def loop_rate(env_spec: str, num_envs: int, updates: int) -> tuple[float, float]:
    """(env steps/s, updates/s) of the in-process training loop (cpu preset) on ``env_spec``: the rates of the
    second half of the updates (the run's second curves row), so start-up and replay warm-up are left out."""
    import tempfile

    from ddc.trainer.rollout import make_env
    from ddc.trainer.run import run

    probe = make_env(env_spec, 1)
    bound = "joint_limits" if probe.action_dim == 29 else "1.0"
    probe.close()
    with tempfile.TemporaryDirectory() as tmp:
        base = cpu_cfg()
        cfg = dataclasses.replace(
            base, runs_dir=__import__("pathlib").Path(tmp), name="bench", progress=False, total_updates=updates,
            log_every=max(1, updates // 2), checkpoint_every=max(1, updates), plot_every=10**6,
            sac=dataclasses.replace(base.sac, learning_starts=1, action_bound=bound),
            rollout=dataclasses.replace(base.rollout, env=env_spec, num_envs=num_envs, workers=-1))
        state = run(cfg)
    return state.last_row["env_steps_per_s"], state.last_row["updates_per_s"]


def _default_env() -> str:
    try:
        import ddc.trainer.env  # noqa: F401

        return "ddc.trainer.env:make_env"
    except ImportError:
        return "ddc.trainer.tasks:make_pendulum"


def main(*, env: str = "", num_envs: int = 32, seconds: float = 3.0, paper_batch: int = 1024,
         loop_updates: int = 30) -> int:
    env = env or _default_env()
    print("measuring raw mj_step ...", flush=True)
    raw = mj_step_rate(1.0)
    tick_limit = raw / 4.0
    cpu = cpu_cfg()
    paper_net, paper_sac = NetCfg(), dataclasses.replace(SacCfg(), batch_size=paper_batch)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; learner updates ...", flush=True)
    t_cpu = update_seconds(cpu.net, cpu.sac)
    t_paper = update_seconds(paper_net, paper_sac, number=2)
    print(f"rollout: {env}, K={num_envs} ...", flush=True)
    sps, k, clips, t_prep = env_rate(env, num_envs, seconds)
    print("rollout + learner in one process ...", flush=True)
    both_sps, both_ups = loop_rate(env, num_envs, loop_updates)
    us = 1e6 / raw
    rows = [
        ("raw mj_step (same run)", f"{raw:,.0f} steps/s", f"G1 plant, one thread; limit {tick_limit:,.0f} env steps/s "
         "(4 physics steps per control tick)"),
        (f"update, cpu preset ({cpu.net.actor_width}/{cpu.net.critic_width}, {cpu.net.num_atoms} atoms, "
         f"batch {cpu.sac.batch_size})", f"{1 / t_cpu:,.2f} updates/s",
         f"{t_cpu * 1e3:.1f} ms = {t_cpu * 1e6 / us:,.0f} × mj_step"),
        (f"update, paper nets (512/768, 501 atoms, batch {paper_batch})", f"{1 / t_paper:,.2f} updates/s",
         f"{t_paper * 1e3:.0f} ms = {t_paper * 1e6 / us:,.0f} × mj_step"),
        (f"rollout only, K={k}", f"{sps:,.0f} env steps/s", f"{sps / tick_limit:.3f} × raw mj_step limit ({env}; "
         "every clip's reference built first)"),
        *([("clip references, once per run", f"{t_prep / clips * 1e3:,.0f} ms per clip",
            f"{clips} clips: {t_prep:,.1f} s, built over a run's first episodes (the loop row below pays it)")]
          if clips else []),
        ("rollout + learner (cpu preset, in process)", f"{both_sps:,.0f} env steps/s",
         f"{both_sps / tick_limit:.3f} × raw limit; {both_ups:.2f} updates/s"),
    ]
    print(table(rows, "ddc bench train — learner and rollout speed (this machine, one run)"))
    return 0
