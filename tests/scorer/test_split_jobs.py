"""How ``ddc score`` spreads its jobs over the local workers (`scorer.cli.split_jobs`), and a run with
nothing left to do."""

from __future__ import annotations

import pathlib
from typing import Any

import pytest

from ddc.scorer import cli
from ddc.scorer.cli import split_jobs


@pytest.mark.parametrize(("jobs", "workers", "envs", "want"), [
    (24, 2, 24, (2, 12)),   # the case: not 24 on one worker and none on the other
    (90, 2, 24, (2, 23)),   # two rounds each of 23 (92 slots for 90 jobs), not 24 + 24 + 24 + 18
    (900, 2, 24, (2, 24)),  # many rounds: the full batch
    (3, 2, 24, (2, 2)),
    (1, 4, 24, (1, 1)),     # one job: one worker, one env
    (5, 8, 4, (5, 1)),      # never more workers than jobs
    (0, 2, 24, (0, 0)),     # nothing to do: nothing to start
    (10, 0, 6, (0, 6)),     # remote workers only
])
def test_split_jobs(jobs: int, workers: int, envs: int, want: tuple[int, int]) -> None:
    assert split_jobs(jobs, workers, envs) == want


@pytest.mark.parametrize("jobs", range(1, 120))
@pytest.mark.parametrize(("workers", "envs"), [(1, 24), (2, 24), (2, 10), (3, 7)])
def test_every_split_covers_the_jobs_in_the_fewest_rounds(jobs: int, workers: int, envs: int) -> None:
    used, k = split_jobs(jobs, workers, envs)
    assert 1 <= used <= min(workers, jobs) and 1 <= k <= envs
    fewest = -(-jobs // (min(workers, jobs) * envs))
    assert -(-jobs // (used * k)) == fewest  # no extra round of batches
    assert used * k * fewest - jobs < used * fewest  # the spare env slots are less than one per batch
    assert used == min(workers, jobs)  # every worker that can have a job gets one


def test_split_jobs_refuses_nonsense() -> None:
    for bad in ((-1, 2, 4), (4, -1, 4), (4, 2, 0)):
        with pytest.raises(ValueError, match="split_jobs"):
            split_jobs(*bad)


def test_a_run_with_every_result_stored_starts_nothing(monkeypatch: pytest.MonkeyPatch,
                                                       tmp_path: pathlib.Path) -> None:
    """All results stored: no router, no worker, no coordinator — the report straight from the store."""
    from ddc.scorer.clips import ClipInfo
    from ddc.scorer.config import ScoreCfg
    from ddc.scorer.store import ResultKey, ResultStore

    clips = [ClipInfo(clip_id=f"c{i}", clip_class="P2F0", support_side="left") for i in range(3)]
    monkeypatch.setattr("ddc.scorer.clips.split_clips", lambda split, motions=None: clips)
    monkeypatch.setattr("ddc.scorer.clips.motion_set_id", lambda motions=None: "set0")
    monkeypatch.setattr(cli, "_score", _refuse)
    reports: list[Any] = []
    monkeypatch.setattr("ddc.scorer.report.write_report", lambda records, out, **kw: reports.append((records, kw)))
    cfg = ScoreCfg(policy=("hold",), out=tmp_path, workers=2)
    jobs, _ = cli.make_jobs(cfg, clips, _hash(cfg))
    store = ResultStore(tmp_path / "store")
    for job in jobs[:2]:
        store.put(ResultKey.of(job), {"protocol": "clean", "result": _result()})
    with pytest.raises(AssertionError, match="would start workers for 1 of 3"):
        cli.run(cfg, quiet=True)
    store.put(ResultKey.of(jobs[2]), {"protocol": "clean", "result": _result()})
    records, _ = cli.run(cfg, quiet=True)
    assert len(records) == 3 and len(reports) == 1
    assert reports[0][1]["meta"]["workers"] == 0  # none started
    assert not (tmp_path / "logs").exists()


def _hash(cfg: Any) -> str:
    from ddc.scorer.runner import config_hash

    return config_hash(cfg.protocol, cfg.envs, noise=cfg.noise_overrides, extra={"motions": "set0"})


def _refuse(cfg: Any, jobs: Any, names: Any, store: Any, **kw: Any) -> Any:
    todo = sum(not store.has(j.key) for j in jobs)
    raise AssertionError(f"would start workers for {todo} of {len(jobs)} jobs ({kw})")


def _result() -> dict[str, Any]:
    from ddc.scorer.metrics import score_trial
    from ddc.scorer.report import json_safe
    from tests.support.synthetic import build, standing_fields

    metrics = score_trial(build(standing_fields()))
    return {"metrics": json_safe(metrics.to_dict()), "clip_class": "P2F0", "support_side": "left"}
