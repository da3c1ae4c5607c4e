"""The package's layout holds: rooms by concern, lower rooms never import higher ones, and imports stay light.

The order (``host_ilc/__init__.py`` and ``docs/architecture.md`` describe it): the base (errors, atomic, the
version) <- protocol <- robot <- learning <- lab <- cli, with firmware (which renders the protocol) and device
(which runs generated firmware and the simulated robot) beside learning, used by the lab.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "host" / "host_ilc"

BASE = {"errors", "atomic", "outpath", "textfile", "_version", "cache", "portable"}
#: room -> the rooms its modules may import (itself included).
ALLOWED = {
    "base": {"base"},
    "protocol": {"base", "protocol"},
    "robot": {"base", "robot"},
    "learning": {"base", "robot", "learning"},
    "firmware": {"base", "protocol", "firmware"},
    "device": {"base", "protocol", "robot", "firmware", "device"},
    "measurement": {"base", "protocol", "robot", "firmware", "device", "measurement"},
    "lab": {"base", "protocol", "robot", "learning", "firmware", "device", "measurement", "lab"},
    "cli": {"base", "protocol", "robot", "learning", "firmware", "device", "measurement", "lab", "cli"},
}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def room_of(module: str) -> str | None:
    """The room of a host_ilc module (None: the package itself, whose re-exports no module may use)."""
    parts = module.split(".")
    if parts[0] != "host_ilc":
        raise ValueError(module)
    if len(parts) == 1:
        return None
    if parts[1] in BASE or parts[1] == "_compat":
        return "base"
    if parts[1] == "__main__":  # python -m host_ilc: the command line's entry point
        return "cli"
    if parts[1] in ALLOWED:
        return parts[1]
    raise LookupError(f"{module} is in no room: put it in one of {sorted(ALLOWED)} (or the base)")


def imports_of(source: str, module: str, is_package: bool) -> list[tuple[int, str]]:
    """(line, host_ilc module) for every import in ``source``, at any depth (lazy imports count)."""
    found = []
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "host_ilc"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "host_ilc":
                continue
            if target == "host_ilc":  # from host_ilc import x: a submodule, or one of the package's re-exports
                for alias in node.names:
                    sub = PACKAGE / alias.name
                    is_module = sub.with_suffix(".py").exists() or (sub / "__init__.py").exists()
                    found.append((node.lineno, f"host_ilc.{alias.name}" if is_module else "host_ilc"))
            else:
                found.append((node.lineno, target))
    return found


def violations(source: str, module: str, is_package: bool = False) -> list[str]:
    """Every import in ``source`` (the module ``module``) that goes against the order, as a readable line."""
    own = room_of(module)
    out = []
    for line, target in imports_of(source, module, is_package):
        room = room_of(target)
        if room is None:
            out.append(
                f"{module}:{line} imports from host_ilc itself (its lazy re-exports are for scripts): "
                "import from the module that defines the name"
            )
        elif own is not None and room not in ALLOWED[own]:
            out.append(
                f"{module}:{line} ({own}) imports {target} ({room}): {own} may import only {sorted(ALLOWED[own])}"
            )
    return out


def package_modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        yield path, module_name(path)


def test_every_module_imports_along_the_order():
    found = []
    for path, module in package_modules():
        if module == "host_ilc":
            continue  # the package's own __init__ re-exports from every room, lazily
        found += violations(path.read_text(encoding="utf-8"), module, path.name == "__init__.py")
    assert not found, "\n".join(found)


@pytest.mark.parametrize(
    "module, source",
    [
        ("host_ilc.robot.plant", "from host_ilc.lab.learn import learn\n"),
        ("host_ilc.learning.simulate", "def f():\n    from host_ilc.device.link import Link\n"),  # lazy counts
        ("host_ilc.device.link", "from ..lab import measure\n"),  # relative
        ("host_ilc.firmware.codegen", "import host_ilc.device.native\n"),
        ("host_ilc.protocol.spec", "from host_ilc.robot import units\n"),
        ("host_ilc.lab.learn", "from host_ilc.cli import main\n"),
        ("host_ilc.lab.learn", "from host_ilc import Link\n"),  # the top-level re-export
    ],
)
def test_the_check_sees_an_import_against_the_order(module, source):
    assert violations(source, module)


def test_the_check_allows_what_the_order_allows():
    assert not violations("from host_ilc.robot.params import DEAParams\nfrom host_ilc.errors import LawError\n",
                          "host_ilc.learning.simulate")  # fmt: skip
    assert not violations("from host_ilc.firmware.codegen import render\n", "host_ilc.device.native")
    assert not violations("from host_ilc.lab import excitation\n", "host_ilc.cli.identify")


def test_every_room_says_what_lives_there_and_what_it_may_import():
    for room in ALLOWED:
        if room == "base":
            continue
        init = PACKAGE / room / "__init__.py"
        doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8")))
        assert doc, f"{init} needs a docstring: what lives there and what it may import"
        assert "import" in doc.lower(), f"{init}'s docstring must say what the room may import"
        modules = {p.stem for p in (PACKAGE / room).iterdir() if p.suffix == ".py" and p.stem != "__init__"}
        modules |= {p.name for p in (PACKAGE / room).iterdir() if (p / "__init__.py").exists()}
        missing = sorted(m for m in modules if m not in doc and m not in {"__main__"})
        assert not missing, f"{init}'s docstring does not mention {missing}"


def test_no_module_sits_outside_a_room():
    loose = sorted(p.stem for p in PACKAGE.glob("*.py") if p.stem not in BASE | {"__init__", "__main__", "_compat"})
    assert not loose, f"put {loose} into a room ({sorted(ALLOWED)})"


def test_no_cli_module_is_over_300_lines():
    long = {p.name: n for p in (PACKAGE / "cli").glob("*.py") if (n := len(p.read_text().splitlines())) > 300}
    assert not long, f"split these command modules: {long}"


def _run(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    return out.stdout


HEAVY = "print(json.dumps(sorted(m for m in ('numpy', 'scipy', 'matplotlib') if m in sys.modules)))"


def test_import_host_ilc_and_version_and_help_load_no_numpy_scipy_matplotlib():
    code = (
        "import json, sys, contextlib, io\n"
        "import host_ilc\n"
        "from host_ilc.cli import main\n"
        "for argv in (['--version'], ['--help']):\n"
        "    with contextlib.redirect_stdout(io.StringIO()):\n"
        "        try:\n"
        "            main(argv)\n"
        "        except SystemExit as exc:\n"
        "            assert exc.code == 0, exc.code\n" + HEAVY
    )
    assert json.loads(_run(code)) == []


def test_the_top_level_names_are_the_library_objects():
    import importlib

    import host_ilc

    for name in host_ilc.__all__:
        value = getattr(host_ilc, name)
        if name in host_ilc._EXPORTS:
            assert value is getattr(importlib.import_module(host_ilc._EXPORTS[name]), name)
    assert host_ilc.load_trajectory is importlib.import_module("host_ilc.robot.trajectory").load
    with pytest.raises(AttributeError, match="no attribute 'nonesuch'"):
        host_ilc.nonesuch  # noqa: B018


def test_every_command_builds_alone_and_in_the_full_parser():
    from host_ilc.cli.main import COMMANDS, build_parser

    full = build_parser()
    for name, _module, _help in COMMANDS:
        alone = build_parser(name)
        for parser in (full, alone):
            with pytest.raises(SystemExit) as exc:
                parser.parse_args([name, "--help"])
            assert exc.value.code == 0


def test_the_01_module_names_forward_with_a_deprecation_warning():
    """Run in a fresh interpreter: the aliases must not leak into this test session's modules."""
    code = (
        "import importlib, json, warnings\n"
        "from host_ilc._compat import MOVED, new_name\n"
        "bad = []\n"
        "for old in sorted(MOVED):\n"
        "    name = 'host_ilc.' + old\n"
        "    with warnings.catch_warnings(record=True) as caught:\n"
        "        warnings.simplefilter('always')\n"
        "        alias = importlib.import_module(name)\n"
        "    new = importlib.import_module(new_name(name))\n"
        "    if not any(issubclass(w.category, DeprecationWarning) and new.__name__ in str(w.message) for w in caught):\n"
        "        bad.append(name + ': no DeprecationWarning naming ' + new.__name__)\n"
        "    public = [k for k in vars(new) if not k.startswith('_')]\n"
        "    if any(getattr(alias, k) is not getattr(new, k) for k in public):\n"
        "        bad.append(name + ': forwards other objects')\n"
        "import host_ilc.laws.d2 as d2\n"
        "from host_ilc.learning.laws.d2 import D2Law\n"
        "if d2.D2Law is not D2Law: bad.append('host_ilc.laws.d2')\n"
        "from host_ilc.link import Link\n"
        "from host_ilc.device.link import Link as New\n"
        "if Link is not New: bad.append('from host_ilc.link import Link')\n"
        "print(json.dumps(bad))\n"
    )
    assert json.loads(_run(code)) == []


def test_the_new_names_import_without_warnings():
    code = (
        "import warnings, importlib, json, pkgutil\n"
        "warnings.simplefilter('error', DeprecationWarning)\n"
        "import host_ilc\n"
        "names = [m.name for m in pkgutil.walk_packages(host_ilc.__path__, 'host_ilc.') if '_compat' not in m.name]\n"
        "for n in names:\n"
        "    if n.endswith('__main__'): continue\n"
        "    importlib.import_module(n)\n"
        "print(json.dumps(len(names)))\n"
    )
    assert json.loads(_run(code)) > 40


def import_graph() -> dict[str, set[str]]:
    """host_ilc module -> the host_ilc modules it imports (lazy imports too; a name in a package counts for
    the package's module that defines it, else the package)."""
    mods = {module: path for path, module in package_modules()}
    graph = {}
    for module, path in mods.items():
        deps = set()
        for _line, target in imports_of(path.read_text(encoding="utf-8"), module, path.name == "__init__.py"):
            while target and target not in mods:
                target = target.rpartition(".")[0]
            if target and target not in (module, "host_ilc"):
                deps.add(target)
        graph[module] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, without recursion)."""
    index, low, on, stack, found, counter = {}, {}, set(), [], [], 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.get(root, ()))))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        found.append(sorted(comp))
    return found


def test_no_two_modules_import_each_other_however_indirectly():
    found = cycles(import_graph())
    assert not found, "break these import cycles (a module of its own for what both need): " + "; ".join(
        " <-> ".join(c) for c in found
    )


def test_the_cycle_check_finds_a_circle_and_only_it():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"d"}, "f": {"f"}}
    assert cycles(graph) == [["a", "b", "c"]]  # a self-import is no cycle between modules
    assert cycles({"x": {"y"}, "y": set()}) == []


def test_the_measurement_room_never_imports_the_lab_and_stays_small():
    graph = import_graph()
    room = {m for m in graph if m.startswith("host_ilc.measurement")}
    assert room and not {d for m in room for d in graph[m] if d.startswith("host_ilc.lab")}
    lines = sum(len((PACKAGE / "measurement" / f"{m.rpartition('.')[2]}.py").read_text().splitlines())
                for m in room if m != "host_ilc.measurement")  # fmt: skip
    assert lines < 3000, f"the measurement room holds {lines} lines: split it by concern"
