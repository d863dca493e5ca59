"""``ddc launch`` pieces that need no processes: argv resolution, role env, CLI parsing, --check."""

from __future__ import annotations

import pathlib
import sys

from ddc.runtime import cli
from ddc.runtime.launcher import EXIT_BAD_STACK, EXIT_OK, LaunchCfg, exit_text, resolve_argv, role_env
from ddc.runtime.session import ENV_CONNECT, ENV_LISTEN, ENV_MODE
from ddc.runtime.stack import parse_stack


def test_resolve_argv() -> None:
    assert resolve_argv(["ddc", "sim", "--band"]) == [sys.executable, "-m", "ddc", "sim", "--band"]
    assert resolve_argv(["python", "x.py"]) == [sys.executable, "x.py"]
    assert resolve_argv(["/bin/echo", "hi"]) == ["/bin/echo", "hi"]


def test_role_env_wires_zenoh_and_pythonpath() -> None:
    stack = parse_stack(
        {
            "name": "s",
            "zenoh": {"connect": ["tcp/10.0.0.2:7447"]},
            "role": [{"name": "a", "argv": ["x"], "env": {"DDC_ZENOH_LISTEN": "tcp/0.0.0.0:0", "X": "y"}}],
        }
    )
    env = role_env(stack, stack.roles[0], endpoint="tcp/127.0.0.1:5555", base={"PYTHONPATH": "/elsewhere"})
    assert env[ENV_MODE] == "peer"
    assert env[ENV_CONNECT] == "tcp/127.0.0.1:5555,tcp/10.0.0.2:7447"
    assert env[ENV_LISTEN] == "tcp/0.0.0.0:0"  # the role's own env wins
    assert env["X"] == "y" and env["DDC_STACK"] == "s" and env["DDC_ROLE"] == "a"
    root = str(pathlib.Path(__file__).resolve().parents[2])
    assert env["PYTHONPATH"].split(":")[:2] == [root, "/elsewhere"]


def test_exit_text() -> None:
    assert (
        exit_text(-2) == "SIGINT"
        and exit_text(-9) == "SIGKILL"
        and exit_text(3) == "3"
        and exit_text(None) == "-"
    )


def test_parser_builds_launch_cfg() -> None:
    args = cli.parse(["s.toml", "--duration", "2.5", "--no-router", "--roles", "sim", "--roles", "control"])
    assert args.stack == pathlib.Path("s.toml")
    assert args.launch == LaunchCfg(duration=2.5, no_router=True, roles=("sim", "control"))


def test_check_rejects_a_role_with_an_unknown_verb_or_flag(tmp_path: pathlib.Path, capsys) -> None:
    f = tmp_path / "s.toml"
    f.write_text('[[role]]\nname = "a"\nargv = ["ddc", "simm", "--mode", "lockstep"]\n'
                 '[[role]]\nname = "b"\nargv = ["ddc", "control", "--mode", "lockstep", "--max-tilt", "1"]\n'
                 '[[role]]\nname = "c"\nargv = ["ddc", "sim", "--mode", "lockstep", "--plant.timestep", "0.004"]\n'
                 '[[role]]\nname = "d"\nargv = ["/bin/true", "--anything"]\n')
    assert cli.main([str(f), "--check"]) == EXIT_BAD_STACK
    err = capsys.readouterr().err
    assert "role 'a'" in err and "unknown verb 'simm'" in err
    assert "role 'b'" in err and "--max-tilt" in err
    assert "role 'c'" not in err and "role 'd'" not in err  # valid nested flag; not a ddc verb
    assert "2 role command line(s) do not parse" in err
    f.write_text('[[role]]\nname = "b"\nargv = ["ddc", "control", "--safety.max-tilt", "0.8"]\n')
    assert cli.main([str(f), "--check"]) == EXIT_OK


def test_check_prints_the_plan(tmp_path: pathlib.Path, capsys) -> None:
    f = tmp_path / "s.toml"
    f.write_text('[[role]]\nname = "a"\nargv = ["ddc", "sim"]\npublishes = ["lowstate:LowState"]\n')
    assert cli.main([str(f), "--check"]) == EXIT_OK
    out = capsys.readouterr().out
    assert "role 'a'" in out and "lowstate:LowState" in out


def test_bad_inputs_exit_2(tmp_path: pathlib.Path, capsys) -> None:
    assert cli.main([str(tmp_path / "nope.toml")]) == EXIT_BAD_STACK
    assert "not found" in capsys.readouterr().err
    assert cli.main([]) == EXIT_BAD_STACK
    f = tmp_path / "s.toml"
    f.write_text('[[role]]\nname = "a"\nargv = ["x"]\n')
    assert cli.main([str(f), "--check", "--roles", "b"]) == EXIT_BAD_STACK
    assert "no role(s) ['b']" in capsys.readouterr().err
    assert cli.main([str(f), "--duration", "-1"]) == EXIT_BAD_STACK
    assert cli.main(["--bogus-flag"]) == EXIT_BAD_STACK
    assert "--bogus-flag" in capsys.readouterr().err


def test_wiring_error_refuses_before_starting(tmp_path: pathlib.Path, capsys) -> None:
    f = tmp_path / "s.toml"
    f.write_text(
        '[[role]]\nname = "sim"\nargv = ["/bin/false"]\npublishes = ["lowstate:LowState"]\n'
        '[[role]]\nname = "ctl"\nargv = ["/bin/false"]\nsubscribes = ["lowstate:LowStateBatch"]\n'
    )
    assert cli.main([str(f)]) == EXIT_BAD_STACK
    err = capsys.readouterr().err
    assert "refusing to launch" in err and "LowStateBatch" in err and "started" not in err


def test_importing_the_runtime_does_nothing() -> None:
    import subprocess

    code = (
        "import sys, threading\n"
        "import ddc.runtime, ddc.runtime.cli, ddc.runtime.launcher, ddc.runtime._watchdog\n"
        "assert threading.active_count() == 1, threading.enumerate()\n"
        "assert 'ddc.schemas' not in sys.modules, 'the registry must resolve message types lazily'\n"
        "print('ok')\n"
    )
    root = pathlib.Path(__file__).resolve().parents[2]
    res = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr
