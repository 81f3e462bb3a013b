"""The package's structure: no import circle, no block of six lines written twice, and a new task type is one
class plus its registration (shown here with a toy type, from YAML to `wbc tasks` and `wbc validate`)."""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

import wbc
from wbc.cli import main
from wbc.registry import TASKS, BuildContext, Param
from wbc.robot import Terms
from wbc.spec import Node
from wbc.tasks import Task, TaskRows

PACKAGE = Path(wbc.__file__).parent


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _runtime_imports(path: Path, modules: set[str]) -> set[str]:
    """The wbc modules ``path`` imports when it runs (imports under ``if TYPE_CHECKING:`` are left out)."""
    tree = ast.parse(path.read_text())
    typing_only: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            typing_only.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    package = _module_name(path) if path.name == "__init__.py" else _module_name(path).rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name in modules)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([base] if base else []))
            for alias in node.names:
                target = f"{base}.{alias.name}"
                out.add(target if target in modules else base)
    return {m for m in out if m in modules}


def test_no_import_circle_in_the_package() -> None:
    files = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = {name: _runtime_imports(path, set(files)) - {name} for name, path in files.items()}
    # a package's __init__ importing its own submodules is how packages are made, not a circle
    graph = {name: {m for m in deps if not (name.startswith(m + ".") and files[m].name == "__init__.py")}
             for name, deps in graph.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(name: str) -> None:
        state[name] = 1
        stack.append(name)
        for dep in sorted(graph[name]):
            if state.get(dep) == 1:
                cycle = [*stack[stack.index(dep):], dep]
                pytest.fail("import circle: " + " -> ".join(cycle))
            if dep not in state:
                visit(dep)
        stack.pop()
        state[name] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name)


def _code_lines(path: Path) -> list[tuple[int, str]]:
    """The file's lines that carry code (not blank, not comments, not docstrings, not imports), whitespace
    folded, with their numbers."""
    tree = ast.parse(path.read_text())
    skip: set[int] = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) and isinstance(
                getattr(body[0], "value", None), ast.Constant) and isinstance(body[0].value.value, str):
            skip.update(range(body[0].lineno, (body[0].end_lineno or body[0].lineno) + 1))
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            skip.update(range(node.lineno, (node.end_lineno or node.lineno) + 1))
    out = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        text = re.sub(r"\s+", " ", line.split("  #")[0]).strip()
        if number in skip or not text or text.startswith("#") or re.fullmatch(r"[\)\]\}\(\[\{,:]*", text):
            continue
        out.append((number, text))
    return out


def test_no_block_of_six_lines_is_repeated_across_modules() -> None:
    where: dict[tuple[str, ...], list[tuple[Path, int]]] = defaultdict(list)
    for path in sorted(PACKAGE.rglob("*.py")):
        lines = _code_lines(path)
        for i in range(len(lines) - 5):
            block = tuple(text for _, text in lines[i: i + 6])
            where[block].append((path, lines[i][0]))
    repeated = [places for places in where.values() if len({p for p, _ in places}) > 1]
    assert not repeated, "blocks of 6 lines in two modules: " + "; ".join(
        ", ".join(f"{p.relative_to(PACKAGE.parent)}:{n}" for p, n in places) for places in repeated[:5])


# -- a new task type from outside the package: one class, one registration ------------------------------------

class Toy(Task):
    """``qdd_j = 0`` on one joint (a brake), with a damping gain: the smallest useful task."""

    type_name = "toy_brake"
    summary = "hold one joint's acceleration at -kd qd (a toy task defined in a test)"
    unit = "rad/s"
    parameters: ClassVar[tuple[Param, ...]] = (Param("joint", "joint name"), Param("kd", "gain", "1/s", 1.0))

    def __init__(self, joint: str, kd: float = 1.0) -> None:
        super().__init__(0.0, kd, 1)
        self.joint = joint

    def bind(self, robot: wbc.Robot) -> None:
        self._index = int(robot.velocity_indices([self.joint])[0])
        self._row = np.eye(robot.nv)[self._index: self._index + 1]
        super().bind(robot)

    def compute(self, terms: Terms, t: float) -> TaskRows:
        return TaskRows(self._row, -self.kd * terms.qd[self._index: self._index + 1])

    def error(self, terms: Terms, t: float) -> np.ndarray:
        return -terms.qd[self._index: self._index + 1]

    @classmethod
    def from_spec(cls, node: Node, context: BuildContext) -> Toy:
        return cls(node.string("joint", required=True), node.number("kd", 1.0, nonnegative=True))

    def to_spec(self) -> dict[str, object]:
        return {"type": self.type_name, "joint": self.joint, "kd": float(self.kd[0])}


@pytest.fixture
def toy_registered() -> object:
    TASKS.register(Toy)
    yield Toy
    TASKS._classes.pop(Toy.type_name)


TOY_STACK = """robot: panda
stack:
  - - {name: brake, type: toy_brake, joint: panda_joint2, kd: 3}
"""


def test_a_toy_task_type_works_from_yaml_dump_tasks_and_validate(
        toy_registered: object, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "toy.yaml"
    path.write_text(TOY_STACK)
    ctrl = wbc.load_stack(path)
    task = ctrl.task("brake")
    assert isinstance(task, Toy) and task.joint == "panda_joint2" and task.kd[0] == 3.0
    robot = ctrl.robot
    qd = np.linspace(-0.3, 0.3, robot.nv)
    result = ctrl.solve(robot.q_rest, qd, 0.0)
    assert result.status is wbc.TickStatus.SOLVED
    np.testing.assert_allclose(result.qdd[1], -3.0 * qd[1], atol=1e-9)  # the brake holds
    again = wbc.load_stack(wbc.dump_stack(ctrl))
    np.testing.assert_array_equal(again.solve(robot.q_rest, qd, 0.0).u, result.u)
    assert main(["tasks"]) == 0
    listing = capsys.readouterr().out
    assert "toy_brake" in listing and "joint (joint name, required)" in listing
    assert main(["validate", str(path)]) == 0
    assert "brake (toy_brake, 1 row, weight 1)" in capsys.readouterr().out
    path.write_text(TOY_STACK.replace("kd: 3", "kd: 3, stiffness: 2"))
    assert main(["validate", str(path)]) == 2
    assert "unknown key 'stiffness'; valid keys are 'name', 'type', 'weight', 'enabled', 'joint', 'kd'" in \
        capsys.readouterr().err
