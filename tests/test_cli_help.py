"""``--help`` reads the same across commands: every option says what it is, shows its default and names its unit
in one metavar style; a command with actions lists them; a usage error says its message first."""

from __future__ import annotations

import argparse
import math
import re
import subprocess
import sys

import pytest

from host_ilc.cli import main
from host_ilc.cli.main import COMMANDS, build_parser

#: commands whose module is edited elsewhere: their checks are expected to fail until the change described for
#: issue 14 item 5 is applied (strict: once it is, the mark must go)
PENDING: dict[str, str] = {}

#: metavar -> the unit the help must then name
UNITS = {"S": "s", "HZ": "Hz", "KV": "kV", "CM": "cm", "KV_PER_S": "kV/s", "PPM": "ppm"}
#: a unit named in a number option's help -> the metavar it must have
METAVAR_OF_UNIT = {"s": "S", "Hz": "HZ", "kV": "KV", "cm": "CM"}


def parsers(parser: argparse.ArgumentParser, prog: str | None = None):
    """(prog, parser) for ``parser`` and every sub-parser below it."""
    yield parser.prog, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):  # aliases map to the same parser
                yield from parsers(sub)


def command_parsers():
    full = build_parser()
    by_command = {}
    for prog, parser in parsers(full):
        words = prog.split()
        if len(words) > 1:
            by_command.setdefault(words[1], []).append((prog, parser))
    return by_command


def options(parser):
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)):
            continue
        yield action


def in_required_group(parser, action) -> bool:
    return any(action in g._group_actions and g.required for g in parser._mutually_exclusive_groups)


def takes_value(action) -> bool:
    return action.nargs != 0


def name(action) -> str:
    return action.option_strings[-1] if action.option_strings else action.dest


def default_problems(action) -> list[str]:
    """What is wrong with how ``action``'s help shows its default (an empty list: nothing)."""
    help_text = action.help or ""
    default = action.default
    if not takes_value(action) or action.required or not action.option_strings:
        return []
    if "default" not in help_text.lower() and "required" not in help_text.lower():
        return [f"{name(action)}: the help shows no default ({help_text!r})"]
    if default is None or default == "":
        return []
    stated = re.search(r"default:?\s+(-?\d[\d_]*(?:\.\d+)?(?:e-?\d+)?)\b", help_text, flags=re.I)
    if isinstance(default, (int, float)) and not isinstance(default, bool):
        if stated is None:
            return [f"{name(action)}: default {default!r} is a number; the help should say 'default {default:g}'"]
        if not math.isclose(float(stated.group(1).replace("_", "")), float(default), rel_tol=1e-9, abs_tol=1e-12):
            return [f"{name(action)}: the help says default {stated.group(1)}, the default is {default!r}"]
        return []
    text = str(default)
    if not re.search(rf"(?<![\w-]){re.escape(text)}(?![\w-])", help_text):
        return [f"{name(action)}: the default {text!r} does not appear in the help ({help_text!r})"]
    return []


def is_number(action) -> bool:
    kind = action.type
    return kind in (int, float) or getattr(kind, "__name__", "") in (
        "positive_float",
        "nonnegative_float",
        "positive_int",
    )


def metavar_problems(action) -> list[str]:
    if not takes_value(action) or action.choices is not None:
        return []
    metavar = action.metavar
    if metavar is None:
        return [f"{name(action)}: no metavar (say what it takes: S, HZ, KV, CM, N, PATH, DIR, ...)"]
    if isinstance(metavar, tuple) or not re.fullmatch(r"[A-Z][A-Z0-9_:]*|\{[^{}]+\}", metavar):
        return [f"{name(action)}: metavar {metavar!r} is not in the style S, KV_PER_S, PATH or {{S,M,PATH.csv}}"]
    problems = []
    unit = UNITS.get(metavar)
    if unit is not None and not re.search(rf"(?<![\w/]){re.escape(unit)}(?![\w/])", action.help or ""):
        problems.append(f"{name(action)}: metavar {metavar} but the help does not name the unit {unit}")
    for named, wanted in METAVAR_OF_UNIT.items() if is_number(action) else ():
        if re.search(rf"(?:,|\bin) {re.escape(named)}\b(?!/)", action.help or "") and metavar != wanted:
            problems.append(f"{name(action)}: its help gives the unit {named}; its metavar should be {wanted}")
    return problems


def help_problems(command: str) -> list[str]:
    problems = []
    for prog, parser in command_parsers()[command]:
        for action in options(parser):
            where = f"{prog} {name(action)}"
            if not (action.help and action.help.strip()) or action.help == argparse.SUPPRESS:
                problems.append(f"{where}: no help text")
                continue
            found = metavar_problems(action) + ([] if in_required_group(parser, action) else default_problems(action))
            problems += [f"{prog} {p}" for p in found]
    return problems


def pending(command: str):
    if command in PENDING:
        return pytest.param(command, marks=pytest.mark.xfail(strict=True, reason=PENDING[command]))
    return command


@pytest.mark.parametrize("command", [pending(c) for c, _m, _h in COMMANDS])
def test_every_option_has_help_a_shown_default_and_a_metavar_with_its_unit(command):
    problems = help_problems(command)
    assert not problems, "\n".join(problems)


def test_every_json_option_says_what_it_prints():
    missing = []
    for found in command_parsers().values():
        for prog, parser in found:
            for action in options(parser):
                if "--json" in action.option_strings and not (action.help and "json" in action.help.lower()):
                    missing.append(f"{prog} --json")
    assert missing == []


# ---------------------------------------------------------------- the checks see what they are meant to
@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        (dict(type=float, default=0.5, metavar="HZ", help="frequency, Hz (0.5)"), "shows no default"),
        (dict(type=float, default=0.5, metavar="HZ", help="frequency, Hz (default 0.25)"), "says default 0.25"),
        (dict(default="sine,triangle", metavar="LIST", help="signals (default: sine)"), "does not appear"),
        (dict(type=float, default=1.0, help="length, s (default 1)"), "no metavar"),
        (dict(type=float, default=1.0, metavar="T", help="length, s (default 1)"), "should be S"),
        (dict(type=float, default=1.0, metavar="KV", help="amplitude (default 1)"), "unit kV"),
        (dict(type=float, default=1.0, metavar="Sec", help="length in s (default 1)"), "not in the style"),
    ],
)
def test_the_help_check_sees_each_kind_of_problem(kwargs, fragment):
    parser = argparse.ArgumentParser()
    action = parser.add_argument("--x", **kwargs)
    problems = default_problems(action) + metavar_problems(action)
    assert any(fragment in p for p in problems), problems


def test_the_help_check_accepts_a_good_option():
    parser = argparse.ArgumentParser()
    action = parser.add_argument("--dt", type=float, default=1e-3, metavar="S", help="sample time, s (default 1e-3)")
    assert default_problems(action) + metavar_problems(action) == []


# ---------------------------------------------------------------- commands with actions list them
@pytest.mark.parametrize("command", ["firmware", "protocol", "plant", "config"])
def test_a_command_with_actions_lists_them_in_its_summary_and_description(command):
    line = dict((c, h) for c, _m, h in COMMANDS)[command]
    (prog, parser), *subs = command_parsers()[command]
    actions = [p.split()[-1] for p, _ in subs]
    assert actions, command
    for action in actions:
        assert re.search(rf"\b{action}\b", line), f"host-ilc --help's line for {command} misses {action}: {line!r}"
        assert re.search(rf"\b{action}\b", parser.description or ""), f"{prog}'s description misses {action}"


def test_protocol_claims_no_action_it_does_not_have():
    line = dict((c, h) for c, _m, h in COMMANDS)["protocol"]
    assert "hash" not in line.split(":")[1] or "header" in line  # 'print its hash' was never an action


# ---------------------------------------------------------------- simulate and learn explain their defaults
def test_simulate_says_why_its_default_law_and_domain_differ_from_learn():
    sim = dict(command_parsers()["simulate"])["host-ilc simulate"]
    by_dest = {a.dest: a for a in sim._actions}
    assert (by_dest["law"].default, by_dest["domain"].default, by_dest["model"].default) == ("adaptive", "u", "linear")
    for dest in ("law", "domain"):
        text = by_dest[dest].help
        assert "learn defaults to norm-optimal in v2" in text and "bench/learn_voltage.py" in text, text


def test_learn_says_why_its_default_law_and_domain_differ_from_simulate():
    from host_ilc.lab.learn import LearnSettings

    lrn = dict(command_parsers()["learn"])["host-ilc learn"]
    by_dest = {a.dest: a for a in lrn._actions}
    defaults = LearnSettings(trajectory="S")
    assert (defaults.law, defaults.domain) == ("norm-optimal", "v2")
    for dest in ("law", "domain"):
        assert "simulate defaults to adaptive in u" in by_dest[dest].help, by_dest[dest].help


def test_learn_help_states_the_defaults_learn_settings_has():
    """learn's options default to None (a resumed run keeps its own); the help must name LearnSettings' values."""
    from host_ilc.lab.learn import LearnSettings

    lrn = dict(command_parsers()["learn"])["host-ilc learn"]
    by_dest = {a.dest: a for a in lrn._actions}
    settings = LearnSettings(trajectory="S")
    attrs = {"trials": "trials", "max_failures": "max_failures", "rest": "rest_s", "gain": "gain",
             "q_cutoff": "q_cutoff_hz", "s_rel": "s_rel", "r_rel": "r_rel", "law": "law", "domain": "domain",
             "mocap": "mocap"}  # fmt: skip
    problems = []
    for dest, attr in attrs.items():
        action = argparse.Namespace(**{**vars(by_dest[dest]), "default": getattr(settings, attr), "required": False})
        action.option_strings = by_dest[dest].option_strings
        problems += default_problems(action)
    assert not problems, "\n".join(problems)


# ---------------------------------------------------------------- usage errors: the message first
@pytest.mark.parametrize(
    "argv, prog, fragment",
    [
        (["info"], "host-ilc info", "the following arguments are required: --port"),
        (["simulate", "--trajectory", "S", "--iterations", "0"], "host-ilc simulate", "must be at least 1"),
        (["firmware", "generate"], "host-ilc firmware generate", "required: --config"),
        (["lern"], "host-ilc", "invalid choice: 'lern'"),
    ],
)
def test_a_usage_error_says_its_message_first_then_where_the_options_are(capsys, argv, prog, fragment):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].startswith(f"{prog}: error: ") and fragment in lines[0], lines
    assert lines[1] == f"({prog} --help for {'the commands' if prog == 'host-ilc' else 'the options'})"
    assert not any(line.startswith("usage:") for line in lines)


def test_a_mistyped_command_or_action_gets_the_near_name(capsys):
    for argv, near in ((["lern"], "learn"), (["firmware", "generat"], "generate"), (["ports", "--jsn"], None)):
        with pytest.raises(SystemExit):
            main(argv)
        first = capsys.readouterr().err.splitlines()[0]
        if near:
            assert first.endswith(f"did you mean {near!r}?"), first
        else:  # the command whose options it is not is named
            assert first.startswith("host-ilc ports: error: unrecognized arguments: --jsn"), first


def test_the_message_comes_first_from_the_installed_entry_point():
    proc = subprocess.run([sys.executable, "-m", "host_ilc", "plant", "check"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.splitlines()[0].startswith("host-ilc plant check: error: the following arguments are required")
