"""The demo's verdict without real processes: the scorer's fall rule on the truths after the band let go,
the exit code it gives, and the summary's last lines."""

from __future__ import annotations

import pathlib

import pytest

from ddc.tools.demo import DemoCfg, DemoResult, _FallWatch, _judge, parse
from tests.scorer.test_live_trial import OFFSET, T, episode, fields, truths
from tests.support import synthetic


def result(**kw: object) -> DemoResult:
    base: dict[str, object] = {"exit_code": 0, "rrd": pathlib.Path("/nonexistent.rrd"), "sim": None, "control": None,
                               "control_modes": [], "wall": 1.0}
    return DemoResult(**{**base, **kw})  # type: ignore[arg-type]


def test_a_fall_after_the_band_let_go_is_the_verdict_and_exit_1() -> None:
    f = fields()
    f["base_pos"][30:, 2] = 0.2
    watch = _FallWatch()
    for tick, truth in truths(f, range(OFFSET, OFFSET + T)).items():
        if tick == OFFSET + 10:
            watch.arm(float(truth.sim_time))  # the band lets go at frame 10
        watch.on_truth(truth)
    res = result()
    _judge(res, None, watch)
    assert res.fell and res.fall_time == pytest.approx(20 * 0.02) and res.code == 1
    assert "verdict      FELL 0.40 s after the band let go (exit 1)" in res.summary()


def test_no_verdict_while_the_band_holds_and_the_stack_code_wins() -> None:
    watch = _FallWatch()
    f = fields()
    f["base_pos"][:, 2] = 0.2  # "fallen", but the band never let go: nothing to judge
    for truth in truths(f, range(OFFSET, OFFSET + 5)).values():
        watch.on_truth(truth)
    res = result()
    _judge(res, None, watch)
    assert res.fell is None and res.code == 0 and "verdict      none: the band never let go" in res.summary()
    assert result(fell=True, exit_code=3).code == 1  # a fall says so, whatever the stack (a killed viewer: 3)
    assert result(fell=False, exit_code=3).code == 3  # no fall: a failed stack says so


def test_a_played_clip_ends_the_summary_with_its_tier_and_metrics() -> None:
    from ddc.scorer.live_trial import LiveTrial

    f = fields()
    live = LiveTrial(episode(f), mass=synthetic.MASS, nominal_base_height=synthetic.NOMINAL_BASE_HEIGHT)
    for tick, truth in truths(f, range(OFFSET - 3, OFFSET + T + 3)).items():
        live.on_truth(truth)
        if tick == OFFSET:
            live.on_frame(0)
    res = result(clip="synthetic")
    _judge(res, live, _FallWatch())
    assert res.fell is False and res.code == 0 and res.metrics is not None
    text = res.summary()
    assert "verdict      stayed up (exit 0)" in text
    assert f"trial        synthetic (left stance): tier {res.metrics.tier.value.upper()}" in text
    assert f"TTF {T * 0.02:.2f} s" in text  # survived the whole episode: the report's TTF


def test_demo_flags() -> None:
    cfg = parse(["--clip", "P2F0-001", "--motions", "m", "--release-band", "0"])
    assert (cfg.clip, cfg.motions, cfg.release_band) == ("P2F0-001", "m", 0.0)
    with pytest.raises(ValueError, match="release-band"):
        DemoCfg(release_band=-1.0)
