"""The layout reads like the algorithm: each stage imports only earlier ones."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "wdrmpc"
#: Stages in the order of the algorithm; shared basics may be imported by every stage.
STAGES = ("config", "families", "network", "data", "dro", "tube", "mpc", "simulation",
          "evaluation", "joint", "summary", "plots", "outputs", "preflight", "runner",
          "backtest", "sweep", "experiments", "cli")
BASICS = ("errors", "_io", "_highs")


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            name = node.module
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("wdrmpc."):
                    out.add(alias.name.split(".")[1])
            continue
        else:
            continue
        if name.startswith("wdrmpc."):
            out.add(name.split(".")[1])
    return out


def test_no_stage_imports_a_later_one() -> None:
    bad = []
    for i, stage in enumerate(STAGES):
        allowed = set(STAGES[: i + 1]) | set(BASICS)
        files = (sorted((SRC / stage).rglob("*.py")) if (SRC / stage).is_dir()
                 else [SRC / f"{stage}.py"])
        for path in files:
            for mod in _imports(path) - allowed:
                bad.append(f"{path.relative_to(SRC)} imports wdrmpc.{mod}")
    assert not bad, "\n".join(bad)


def test_every_module_has_a_stage() -> None:
    top = {p.stem for p in SRC.glob("*.py")} | {p.name for p in SRC.iterdir() if p.is_dir()
                                                 and (p / "__init__.py").is_file()}
    assert top - {"__init__", "__main__"} <= set(STAGES) | set(BASICS)


def test_basics_import_no_stage() -> None:
    for name in BASICS:
        mods = _imports(SRC / f"{name}.py")
        assert not mods & set(STAGES), (name, mods)


def _private_imports(path: Path) -> set[str]:
    """``wdrmpc.<package>._<module>`` paths that ``path`` imports from."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
    return {n for n in names if n.startswith("wdrmpc.") and len(n.split(".")) > 2
            and n.split(".")[2].startswith("_")}


def test_no_stage_reaches_into_another_stage_private_module() -> None:
    bad = []
    for path in sorted(SRC.rglob("*.py")):
        own = path.relative_to(SRC).parts[0].removesuffix(".py")
        for mod in _private_imports(path):
            if mod.split(".")[1] != own:
                bad.append(f"{path.relative_to(SRC)} imports {mod}: import it from "
                           f"wdrmpc.{mod.split('.')[1]} (its __init__ exports)")
    assert not bad, "\n".join(bad)
