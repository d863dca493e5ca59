"""Idle means idle: a lockstep sim worker and controller, real processes over real Zenoh, stop stepping once
every env's episode (a real clip) is over, and wake again for the next episodes."""

from __future__ import annotations

import pathlib
import re
import time

import pytest

from ddc.motions.config import MotionsCfg
from ddc.motions.dataset import build, episode_data
from ddc.schemas.messages import Operator
from ddc.scorer.clips import split_clips
from ddc.scorer.runner import episode_message
from tests.e2e.stackutil import Latest, stack, wait_until

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def motions(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    out = tmp_path_factory.mktemp("idle-motions") / "set"
    return build(MotionsCfg(per_class=4, classes=("P2F0",), out=out, workers=1, progress=False))


def _alive(node) -> set[str]:  # type: ignore[no-untyped-def]
    from ddc.runtime.topics import list_alive

    return {role for role, _ in list_alive(node.session, timeout_s=0.5)}


def test_a_finished_lockstep_pair_stops_stepping(motions: pathlib.Path) -> None:
    clips = [c.clip_id for c in split_clips("test", str(motions))][:2]
    eps = [episode_data(c, str(motions)) for c in clips]
    frames = max(ep.num_frames for ep in eps)
    with stack() as s:
        s.start("sim", "sim", "--mode", "lockstep", "--robot", "idle0", "--num-envs", "2")
        s.start("control", "control", "--mode", "lockstep", "--robot", "idle0", "--policy", "playback",
                "--motions", str(motions), "--report-every", "0")
        node = s.node("idle0")
        truths = Latest(keep=True)
        node.subscribe("truth_batch", truths)
        assert wait_until(lambda: {"sim", "control"} <= _alive(node)), s.output("sim") + s.output("control")
        for round_ in range(2):
            for env, ep in enumerate(eps):
                node.publish("episode", episode_message(ep, env=env, seed=0, episode_id=f"r{round_}e{env}"))
            want = (round_ + 1) * (frames + 1)  # ticks 0..frames of each round: the last state goes unanswered
            assert wait_until(lambda w=want: truths.count >= w, timeout_s=120), s.output("sim") + s.output("control")
            time.sleep(1.0)  # a pair that kept ticking would publish hundreds more batches meanwhile
            assert truths.count == want
            assert [int(t) for t in truths.all[-1].tick] == [frames, frames]
        node.publish("operator", Operator(action="shutdown"))
        for name in ("sim", "control"):
            assert s.procs[name].wait(timeout=30) == 0, s.output(name)
        sim_out, ctl_out = s.output("sim"), s.output("control")
        node.close()
    applied = re.search(r"(\d+)/(\d+) commands applied", sim_out)
    assert applied is not None, sim_out
    assert int(applied.group(1)) == int(applied.group(2)) == 2 * frames  # every command applied, none after the end
    sent = re.search(r"(\d+) states in, (\d+) commands out", ctl_out)
    assert sent is not None, ctl_out
    assert int(sent.group(1)) == 2 * (frames + 1) and int(sent.group(2)) == 2 * 2 * frames  # K = 2 per batch
