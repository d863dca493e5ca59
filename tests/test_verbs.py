"""The one CLI machinery (`ddc.verbs`): nested flags, docstring help, one-line usage errors, clean exits
on Ctrl-C and closed pipes, and a sweep over every verb and every config."""

from __future__ import annotations

import dataclasses
import pathlib
import re
import signal
import subprocess
import sys
import tomllib

import pytest

from ddc import cli, verbs
from ddc.controller.config import ControlCfg
from ddc.runtime.role import parse_role
from ddc.sim_worker.config import SimCfg

REPO = pathlib.Path(__file__).resolve().parents[1]


def test_nested_fields_are_reachable_from_argv() -> None:
    args = parse_role(ControlCfg, ["--policy", "balance", "--balance.dcm-gain", "3.5", "--balance.kp-arm",
                                   *["1"] * 7, "--balance.estimator.noise-window", "9", "--safety.max-tilt", "0.7",
                                   "--protocol", "noisy", "--noise.orientation-std", "0"], prog="ddc control",
                      description="")
    cfg = args.cfg
    assert cfg.balance.dcm_gain == 3.5 and cfg.balance.kp_arm == (1.0,) * 7
    assert cfg.balance.estimator.noise_window == 9
    assert cfg.safety.max_tilt == 0.7 and cfg.noise.orientation_std == 0.0
    assert cfg.balance.kp_stance == ControlCfg().balance.kp_stance  # untouched fields keep their defaults
    sim = parse_role(SimCfg, ["--mode", "lockstep", "--plant.timestep", "0.004", "--plant.foot-friction", "0.8",
                              "--band.enabled", "--band.stiffness", "100"], prog="ddc sim", description="").cfg
    assert sim.plant.timestep == 0.004 and sim.decimation == 5 and sim.plant.foot_friction == 0.8
    assert sim.band.enabled and sim.band.stiffness == 100.0


def test_old_noise_spelling_maps_onto_the_nested_fields() -> None:
    from ddc.controller.cli import parse

    old = parse(["--protocol", "noisy", "--noise", "orientation_std=0", "--noise=gyro_bias_std=0.01"]).cfg
    new = parse(["--protocol", "noisy", "--noise.orientation-std", "0", "--noise.gyro-bias-std", "0.01"]).cfg
    assert old == new and old.noise.orientation_std == 0.0 and old.noise.gyro_bias_std == 0.01
    with pytest.raises(verbs.UsageError, match="NAME one of"):
        parse(["--protocol", "noisy", "--noise", "orientation=0"])


def test_a_repeated_tuple_flag_accumulates() -> None:
    from ddc.scorer.cli import parse

    _, cfg = parse(["--policy", "hold", "--limit", "1", "--policy", "playback", "balance"])
    assert cfg.policy == ("hold", "playback", "balance") and cfg.limit == 1


def test_help_comes_from_the_field_docstrings(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["control", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--balance.kp-stance" in out and "--safety.ramp-time" in out and "--noise.orientation-std" in out
    flat = " ".join(out.replace("│", " ").split())
    # a docstring written over several lines reads as one paragraph (no break before "each episode's")
    assert "one-step-delayed joint-velocity noise; seeded by each episode's seed)" in flat
    assert "(default: None)" not in out and "(default: )" not in out and "(default: '')" not in out
    assert "Stiff hips and knee so the leg is a rigid strut" in flat  # BalanceCfg.kp_stance's docstring


def test_a_usage_error_is_one_line_and_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["sim", "--no-such-flag", "3"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ddc sim: error: ") and "--no-such-flag" in err and "\n" not in err
    assert cli.main(["sim", "--num-envs", "two"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--num-envs" in err and "\n" not in err
    assert cli.main(["sim", "--mode", "realtime", "--num-envs", "3"]) == 2  # __post_init__ refuses it
    assert capsys.readouterr().err.strip() == "ddc sim: error: realtime mode plays exactly one robot (--num-envs 1)"
    assert cli.main(["nope"]) == 2
    assert "unknown verb 'nope'" in capsys.readouterr().err


def test_condense_error_keeps_the_message_and_suggestion() -> None:
    rule = "│ ──────────────────────────────── │\n"
    box = ("╭─ Unrecognized options ───────────╮\n│ Unrecognized options: --envz     │\n" + rule
           + "│ Perhaps you meant:               │\n│     --envs INT                   │\n" + rule
           + "│ For full helptext, run x --help  │\n╰──────────────────────────────────╯\n")
    assert verbs.condense_error(box) == "Unrecognized options: --envz (did you mean --envs?)"


def test_verbs_with_subcommands_name_them_in_the_usage_line(capsys: pytest.CaptureFixture[str]) -> None:
    for verb, subs in (("score", "run|sweep|coordinator|worker"), ("motions", "build|card|check"),
                       ("bench", "model|loop|score"), ("secure", "init|acl"), ("check", "com")):
        assert cli.main([verb, "--help"]) == 0
        usage = capsys.readouterr().out.splitlines()[0]
        assert usage.startswith(f"usage: ddc {verb} ") and subs in usage, usage


def _subcommand_argvs() -> list[list[str]]:
    argvs = [[verb] for verb in cli.VERBS]
    for verb in ("score", "motions", "bench", "secure", "check"):
        module = __import__(cli.VERBS[verb][0], fromlist=["SUBCOMMANDS"])
        subs = getattr(module, "SUBCOMMANDS", None) or getattr(module, "CHECKS", {})
        argvs += [[verb, sub] for sub in subs]
    return argvs


@pytest.mark.parametrize("argv", _subcommand_argvs(), ids=lambda a: " ".join(a))
def test_every_verb_and_subcommand_has_help(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main([*argv, "--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: ddc {' '.join(argv)}") and "(default: None)" not in out
    assert "2-core" not in out and not re.search(r"\d s at [\d /]+ envs", out)  # no machine-specific timings
    assert "DESIGN" not in out and "G1_FACTS" not in out and "STYLE.md" not in out  # docs not in the repository


def _config_classes() -> list[type]:
    from ddc.motions.cli import SUBCOMMANDS as MOTIONS
    from ddc.runtime.cli import LaunchArgs
    from ddc.runtime.secure_cli import AclCfg
    from ddc.scorer.cli import SUBCOMMANDS as SCORE
    from ddc.scorer.viewer.cli import ViewCfg
    from ddc.tools.bench.cli import SUBCOMMANDS as BENCH
    from ddc.tools.check import CHECKS
    from ddc.tools.demo import DemoCfg

    classes = [SimCfg, ControlCfg, ViewCfg, LaunchArgs, AclCfg, DemoCfg]
    classes += [c for c, _ in (*MOTIONS.values(), *SCORE.values(), *BENCH.values())]
    classes += [c for c, _, _ in CHECKS.values()]
    return classes


@pytest.mark.parametrize("cls", _config_classes(), ids=lambda c: c.__name__)
def test_every_config_builds_with_defaults_and_is_frozen(cls: type) -> None:
    cfg = cls()
    assert dataclasses.is_dataclass(cfg)
    field = dataclasses.fields(cfg)[0] if dataclasses.fields(cfg) else None
    if field is not None:
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(cfg, field.name, getattr(cfg, field.name))


def test_related_verbs_share_their_defaults() -> None:
    from ddc.scorer.config import ScoreCfg
    from ddc.scorer.distributed import CoordinatorCfg
    from ddc.scorer.sweep import SweepCfg
    from ddc.tools.bench.cli import ScoreBenchCfg

    score, sweep, bench = ScoreCfg(), SweepCfg(), ScoreBenchCfg()
    assert score.envs == sweep.envs == bench.envs and score.workers == sweep.workers == bench.workers
    assert CoordinatorCfg().store == score.out / "store"


@pytest.mark.parametrize("stack", sorted((REPO / "stacks").glob("*.toml")), ids=lambda p: p.name)
def test_stack_files_parse_onto_the_nested_configs(stack: pathlib.Path) -> None:
    roles = tomllib.loads(stack.read_text())["role"]
    for role in roles:
        argv = role["argv"]
        assert argv[0] == "ddc"
        assert cli.check_argv(argv[1:]) is None, (role["name"], argv)
    from ddc.sim_worker.cli import parse as parse_sim

    sims = [parse_sim(r["argv"][2:]).cfg for r in roles if r["argv"][1] == "sim"]
    if stack.name == "stand_realtime.toml":
        assert sims[0].band.enabled and sims[0].mode == "realtime"


def _ddc(*args: str, **kw: object) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "ddc", *args], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)  # type: ignore[call-overload]


@pytest.mark.timeout(120)
def test_ctrl_c_exits_130_without_a_traceback(tmp_path: pathlib.Path) -> None:
    from ddc.runtime.session import free_tcp_endpoint

    port = free_tcp_endpoint().rsplit(":", 1)[1]
    proc = _ddc("view", "--rrd", str(tmp_path / "v.rrd"), "--grpc-port", port, "--zenoh.connect",
                free_tcp_endpoint())
    assert proc.stdout is not None
    line = proc.stdout.readline()  # the server line: the verb's body is running
    assert "gRPC server" in line, proc.communicate(timeout=30)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err and "interrupted" in err


@pytest.mark.timeout(120)
def test_ctrl_c_stops_a_verb_started_with_sigint_ignored(tmp_path: pathlib.Path) -> None:
    # a background job of a shell inherits SIGINT ignored; the launcher still stops roles with SIGINT
    from ddc.runtime.session import free_tcp_endpoint

    port = free_tcp_endpoint().rsplit(":", 1)[1]
    proc = _ddc("view", "--rrd", str(tmp_path / "v.rrd"), "--grpc-port", port, "--zenoh.connect",
                free_tcp_endpoint(), preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert "gRPC server" in line, proc.communicate(timeout=30)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err


@pytest.mark.timeout(120)
def test_a_closed_pipe_exits_quietly() -> None:
    proc = _ddc("secure", "acl")
    assert proc.stdout is not None
    proc.stdout.close()  # like `| head` that has read enough
    err = proc.stderr.read() if proc.stderr is not None else ""
    proc.wait(timeout=60)
    assert proc.returncode == verbs.EXIT_BROKEN_PIPE, err
    assert "Traceback" not in err and "BrokenPipe" not in err
