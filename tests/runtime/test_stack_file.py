"""Stack files: parsing, validation, and the wiring check that refuses mismatched message types."""

from __future__ import annotations

import pathlib
import tomllib

import pytest

from ddc.runtime.stack import StackError, TopicUse, check_wiring, load_stack, parse_stack

STACKS = pathlib.Path(__file__).resolve().parents[2] / "stacks"


def stack_of(*roles: dict, **top) -> object:
    return parse_stack({"name": "t", **top, "role": list(roles)})


def role(name: str, publishes=(), subscribes=(), **kw) -> dict:
    return {
        "name": name,
        "argv": ["python", "-c", "pass"],
        "publishes": list(publishes),
        "subscribes": list(subscribes),
        **kw,
    }


@pytest.mark.parametrize("path", sorted(STACKS.glob("*.toml")), ids=lambda p: p.name)
def test_example_stacks_parse_and_wire_cleanly(path: pathlib.Path) -> None:
    stack = load_stack(path)
    report = check_wiring(stack)
    assert report.ok, report.errors
    assert report.warnings == ()
    assert stack.roles and all(r.argv[0] == "ddc" for r in stack.roles)


def test_example_stacks_exist() -> None:
    names = {p.name for p in STACKS.glob("*.toml")}
    assert {"stand_realtime.toml", "lockstep.toml"} <= names


def test_full_role_parses(tmp_path: pathlib.Path) -> None:
    text = """
name = "demo"
grace_s = 2
[zenoh]
endpoint = "tcp/127.0.0.1:0"
listen = ["tcp/0.0.0.0:0"]
[[role]]
name = "sim"
argv = ["ddc", "sim"]
env = { A = "1", B = 2, C = true }
cwd = "sub"
restart = "on-failure"
max_restarts = 4
backoff_s = 0.5
required = false
stop_signal = "SIGTERM"
publishes = ["lowstate:LowState", "truth"]
subscribes = ["lowcmd"]
"""
    f = tmp_path / "demo.toml"
    f.write_text(text)
    stack = load_stack(f)
    assert stack.name == "demo" and stack.grace_s == 2.0 and stack.path == f
    assert stack.zenoh.endpoint == "tcp/127.0.0.1:0" and stack.zenoh.listen == ("tcp/0.0.0.0:0",)
    r = stack.role("sim")
    assert r.argv == ("ddc", "sim")
    assert dict(r.env) == {"A": "1", "B": "2", "C": "1"}
    assert r.cwd == tmp_path / "sub"
    assert (r.restart, r.max_restarts, r.backoff_s, r.required, r.stop_signal) == (
        "on-failure",
        4,
        0.5,
        False,
        "SIGTERM",
    )
    assert r.publishes == (TopicUse(topic="lowstate", message="LowState"), TopicUse(topic="truth"))
    assert str(r.publishes[0]) == "lowstate:LowState"


def test_defaults() -> None:
    stack = stack_of(role("a"))
    r = stack.roles[0]
    assert (r.restart, r.required, r.stop_signal, r.interactive) == ("never", True, "SIGINT", False)
    assert stack.zenoh.router is True and stack.zenoh.endpoint == "tcp/127.0.0.1:7447"


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"role": [{"name": "a"}]}, "missing required key 'argv'"),
        ({"role": [{"name": "a", "argv": []}]}, "argv must name a program"),
        ({"role": [{"name": "a", "argv": "ddc sim"}]}, "list of strings"),
        ({"role": [{"name": "a", "argv": ["x"], "restart": "sometimes"}]}, "restart must be one of"),
        ({"role": [{"name": "a", "argv": ["x"], "max_restarts": -1}]}, ">= 0"),
        ({"role": [{"name": "a", "argv": ["x"], "max_restarts": True}]}, "expected a number"),
        ({"role": [{"name": "a", "argv": ["x"], "argvv": ["y"]}]}, "unknown key"),
        ({"role": [{"name": "router", "argv": ["x"]}]}, "reserved"),
        ({"role": [{"name": "a b", "argv": ["x"]}]}, "name must be"),
        ({"role": [{"name": "a", "argv": ["x"]}, {"name": "a", "argv": ["y"]}]}, "two roles are called 'a'"),
        ({"role": [{"name": "a", "argv": ["x"], "stop_signal": "SIGUSR1"}]}, "stop_signal"),
        ({"role": [{"name": "a", "argv": ["x"], "publishes": ["lowstate:"]}]}, "empty message type"),
        ({"roles": []}, "unknown key"),
        ({"role": {"name": "a"}}, r"\[\[role\]\]"),
        ({"zenoh": {"endpoint": "localhost:7447"}}, "bad zenoh endpoint"),
        ({"zenoh": {"mode": "router"}}, "peer' or 'client"),
        ({"zenoh": {"routr": True}}, "unknown key"),
        (
            {
                "role": [
                    {"name": "a", "argv": ["x"], "interactive": True},
                    {"name": "b", "argv": ["x"], "interactive": True},
                ]
            },
            "at most one role may be interactive",
        ),
    ],
)
def test_bad_stacks_are_refused(data: dict, match: str) -> None:
    with pytest.raises(StackError, match=match):
        parse_stack(data)


def test_unreadable_files(tmp_path: pathlib.Path) -> None:
    with pytest.raises(StackError, match="not found"):
        load_stack(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[[role]\nname=")
    with pytest.raises(StackError, match="not valid TOML"):
        load_stack(bad)


# -- wiring -----------------------------------------------------------------------------------


def test_mismatched_types_name_the_topic_and_both_types() -> None:
    stack = stack_of(
        role("sim", publishes=["lowstate:LowState"]),
        role("control", subscribes=["lowstate:LowStateBatch"]),
    )
    report = check_wiring(stack)
    assert not report.ok
    first = report.errors[0]
    assert "'lowstate'" in first and "LowStateBatch" in first and "LowState " in first + " "
    assert "'control'" in first and "'sim'" in first
    assert any("registry" in e for e in report.errors)


def test_type_disagreeing_with_the_registry_alone_is_an_error() -> None:
    report = check_wiring(
        stack_of(role("sim", publishes=["lowstate:LowCmd"]), role("c", subscribes=["lowstate"]))
    )
    assert len(report.errors) == 1 and "carries LowState (registry)" in report.errors[0]


def test_publishers_disagreeing_with_each_other() -> None:
    report = check_wiring(
        stack_of(role("a", publishes=["lowcmd:LowCmd"]), role("b", publishes=["lowcmd:LowCmdBatch"]))
    )
    assert any("publish different types" in e for e in report.errors)


def test_unknown_topic_and_bad_type_names() -> None:
    report = check_wiring(
        stack_of(role("a", publishes=["lowstat"]), role("b", subscribes=["lowcmd:low cmd"]))
    )
    assert any("unknown topic 'lowstat'" in e and "did you mean 'lowstate'" in e for e in report.errors)
    assert any("is not a message NAME" in e for e in report.errors)


def test_liveliness_topic_takes_no_type() -> None:
    assert check_wiring(stack_of(role("a", publishes=["alive"]))).ok
    report = check_wiring(stack_of(role("a", publishes=["alive:LowState"])))
    assert "liveliness" in report.errors[0]


def test_namespaced_names_match_bare_ones() -> None:
    report = check_wiring(
        stack_of(
            role("sim", publishes=["lowstate:ddc.LowState"]), role("c", subscribes=["lowstate:LowState"])
        )
    )
    assert report.ok and report.warnings == ()


def test_subscriber_without_publisher_is_a_warning() -> None:
    report = check_wiring(stack_of(role("control", subscribes=["lowstate:LowState"])))
    assert report.ok
    assert (
        len(report.warnings) == 1 and "'lowstate'" in report.warnings[0] and "'control'" in report.warnings[0]
    )


def test_untyped_entries_are_fine() -> None:
    report = check_wiring(
        stack_of(role("sim", publishes=["lowstate"]), role("c", subscribes=["lowstate:LowState"]))
    )
    assert report.ok and report.warnings == ()


def test_example_toml_in_docstring_parses() -> None:
    import ddc.runtime.stack as stack_module

    doc = stack_module.__doc__ or ""
    block = doc.split("::", 1)[1].split("\nWiring", 1)[0]
    text = "\n".join(line[4:] for line in block.splitlines())
    stack = parse_stack(tomllib.loads(text))
    assert stack.roles[0].name == "sim" and check_wiring(stack).ok


def test_shipped_stacks_resolve_from_any_directory(tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from ddc.runtime.stack import SHIPPED_STACKS

    monkeypatch.chdir(tmp_path)  # not the repository root: "stacks/..." is not under the working directory
    for spelling in ("stacks/stand_realtime.toml", "stand_realtime.toml", "stand_realtime"):
        stack = load_stack(spelling)
        assert stack.name == "stand_realtime" and stack.path == SHIPPED_STACKS / "stand_realtime.toml", spelling
    (tmp_path / "stand_realtime.toml").write_text('name = "mine"\n')  # a file where the user is wins
    assert load_stack("stand_realtime.toml").name == "mine"
    with pytest.raises(StackError, match=r"not found: nope\.toml .*stand_realtime"):
        load_stack("nope.toml")


def test_launch_check_finds_a_shipped_stack_from_another_directory(tmp_path: pathlib.Path) -> None:
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "ddc", "launch", "--check", "stacks/lockstep.toml"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
