"""The house's import rules, read from the code itself (ast), and the one owner of each number.

Layers (docs/design.md's module map): the leaves ``vfil.atomic``, ``vfil.timebase``,
``vfil.channels``, ``vfil.plotting``, ``vfil.processes`` and ``vfil.arguments`` may be imported by
every layer and import nothing of ours but each other; ``control`` and ``data`` import nothing
else of ours; ``robot`` holds the interface and its simulator; ``supervisor`` (the safety
envelope over the follower and its command) uses robot and control; ``rig`` joins robot and
control under the supervisor; ``tasks`` defines the wiping task on the rig and the data;
``teleop`` and ``runtime`` use robot, control and the supervisor (teleop also the task and the
data it records); ``model`` and ``interop`` use data; ``train`` uses model and data;
``eval`` may use all of those but never ``teleop``; ``presets``, ``render`` (which replays
trials and demonstrations) and ``reproduce`` compose everything; ``cli`` sits on top. Every
import counts, including those inside functions. There must be no circle.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
LEAVES = {"atomic", "timebase", "channels", "plotting", "processes", "arguments", "jit"}
ALLOWED: dict[str, set[str]] = {
    "atomic": set(),
    "timebase": set(),
    "channels": set(),
    "plotting": {"atomic"},
    "processes": set(),
    "arguments": set(),
    "jit": set(),
    "control": set(),
    "data": set(),
    "robot": set(),
    "supervisor": {"robot", "control"},
    "rig": {"robot", "control", "supervisor"},
    "tasks": {"robot", "control", "supervisor", "rig", "data"},
    "teleop": {"robot", "control", "supervisor", "rig", "tasks", "data"},
    "runtime": {"robot", "control", "supervisor"},
    "model": {"data"},
    "interop": {"data"},
    "train": {"model", "data"},
    "eval": {
        "robot",
        "control",
        "supervisor",
        "rig",
        "tasks",
        "data",
        "runtime",
        "model",
        "train",
    },
    "presets": {
        "model",
        "data",
        "train",
        "teleop",
        "eval",
        "tasks",
        "runtime",
        "robot",
        "rig",
        "supervisor",
    },
}
ALLOWED["render"] = ALLOWED["presets"]
ALLOWED["reproduce"] = ALLOWED["presets"] | {"presets", "render"}
ALLOWED["cli"] = ALLOWED["reproduce"] | {"reproduce", "control", "interop"}


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted((SRC / "vfil").rglob("*.py")):
        parts = path.relative_to(SRC).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> Iterator[tuple[str, int]]:
    """(imported vfil module, line) for every import in the file, wherever it stands."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "vfil":
                    yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            if target.split(".")[0] != "vfil":
                continue
            for alias in node.names:  # `from vfil.data import dataset` imports a module
                sub = f"{target}.{alias.name}"
                yield (sub if sub in MODULES else target), node.lineno


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "vfil"


def _edges() -> dict[str, set[str]]:
    return {
        name: {target for target, _ in _imports(name, path) if target in MODULES}
        for name, path in MODULES.items()
    }


def test_every_layer_is_known() -> None:
    unknown = {_layer(m) for m in MODULES} - set(ALLOWED) - {"vfil"}
    assert not unknown, f"add the layer(s) {sorted(unknown)} to ALLOWED and to docs/design.md"


def test_no_import_breaks_the_layering() -> None:
    broken = []
    for name, path in MODULES.items():
        layer = _layer(name)
        if layer == "vfil":
            continue
        allowed = ALLOWED[layer] | {layer, "vfil"}
        if layer not in LEAVES:
            allowed |= LEAVES
        for target, line in _imports(name, path):
            if _layer(target) not in allowed:
                broken.append(f"{path.relative_to(SRC.parent)}:{line}: {name} imports {target}")
    assert not broken, "imports against the layering:\n" + "\n".join(broken)


def test_eval_imports_nothing_from_teleop() -> None:
    found = [
        f"{name} -> {target}"
        for name, path in MODULES.items()
        if _layer(name) == "eval"
        for target, _ in _imports(name, path)
        if _layer(target) == "teleop"
    ]
    assert found == []


def test_the_runtime_never_imports_the_model_nor_the_controller_mujoco() -> None:
    for name, path in MODULES.items():
        text = path.read_text(encoding="utf-8")
        if _layer(name) == "runtime":
            assert all(_layer(t) != "model" for t, _ in _imports(name, path)), name
        if _layer(name) == "control":
            assert "mujoco" not in text, f"{name}: the controller knows nothing of MuJoCo"


def test_there_is_no_circle() -> None:
    edges = _edges()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in edges:
        if v not in index:
            visit(v)
    # A package's face (__init__) re-exporting its own modules is no circle of meaning.
    circles = [c for c in circles if not all(m.split(".")[:2] == c[0].split(".")[:2] for m in c)]
    assert circles == []


OWNED: dict[str, str | None] = {
    "BASE_FREQUENCY_HZ": "vfil.timebase",
    "MODEL_RATE_HZ": "vfil.timebase",
    "CONTROL_PERIOD_S": "vfil.timebase",
    "SAMPLE_RATE_HZ": "vfil.timebase",
    "N_JOINTS": "vfil.channels",
    "NUM_JOINTS": None,
    "F2FL_INPUT_SIZE": None,
    "INPUT_SIZE": "vfil.channels",
    "OUTPUT_SIZE": "vfil.channels",
    "VELOCITY_COLUMNS": "vfil.channels",
    "Method": "vfil.timebase",
    "model_period_s": "vfil.timebase",
    "GroundTruth": "vfil.data.episode",
    "run_trial": "vfil.eval.trial",
}
#: Fields and parameters that hold f0 or F: none may carry its own number.
TIME_BASE_NAMES = {"base_frequency_hz", "model_rate_hz", "playback_base_frequency_hz", "f0"}


def _definitions() -> Iterator[tuple[str, str, int]]:
    """(name, module, line) of every module-level name and every top-level def or class."""
    for module, path in MODULES.items():
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.FunctionDef | ast.ClassDef):
                yield node.name, module, node.lineno
            elif isinstance(node, ast.Assign):
                for t in node.targets:
                    if isinstance(t, ast.Name):
                        yield t.id, module, node.lineno
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                yield node.target.id, module, node.lineno


@pytest.mark.parametrize("name", sorted(OWNED))
def test_each_number_and_name_has_one_owner(name: str) -> None:
    where = sorted({m for n, m, _ in _definitions() if n == name})
    owner = OWNED[name]
    expected = [] if owner is None else [owner]
    assert where == expected, f"{name} is defined in {where}, expected only in {expected}"


def test_f0_and_f_are_written_as_numbers_only_in_the_time_base() -> None:
    literal = []
    for module, path in MODULES.items():
        if module == "vfil.timebase":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            pairs: list[tuple[str, ast.expr | None]] = []
            if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                pairs.append((node.target.id, node.value))
            elif isinstance(node, ast.Assign):
                pairs += [(t.id, node.value) for t in node.targets if isinstance(t, ast.Name)]
            elif isinstance(node, ast.arguments):
                args = [*node.posonlyargs, *node.args]
                named = [a.arg for a in args[len(args) - len(node.defaults) :]]
                pairs += zip(named, node.defaults, strict=True)
                kw = zip(node.kwonlyargs, node.kw_defaults, strict=True)
                pairs += [(a.arg, d) for a, d in kw if d is not None]
            elif isinstance(node, ast.keyword) and node.arg:
                pairs.append((node.arg, node.value))
            for target, value in pairs:
                if (
                    target in TIME_BASE_NAMES
                    and isinstance(value, ast.Constant)
                    and isinstance(value.value, int | float)
                ):
                    literal.append(f"{module}:{value.lineno}: {target} = {value.value}")
    assert literal == [], "f0 / F written as a number outside vfil.timebase:\n" + "\n".join(literal)
