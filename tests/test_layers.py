"""The package's layers: no module imports one above it (issue 11).

hand / objects -> contact -> data -> models -> pipeline / evaluate -> viz / demo -> cli, over a base that every
layer may use (errors, constants, paths, atomic files). Every import is checked, also those inside functions
(lazy imports are still dependencies). Besides the order, the click widget imports nothing from ``models``.
"""
from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "clickdiff_lite"

#: Layer of each top-level module or sub-package of clickdiff_lite (higher may import lower, never the reverse).
LAYERS = {
    # 0: the base
    "errors": 0, "constants": 0, "paths": 0, "_io": 0, "_figure": 0, "manifest": 0, "runlock": 0, "cli_types": 0,
    "__init__": 0,
    # 1: what the paper's objects are made of
    "hand": 1, "objects": 1, "grasps": 1,
    # 2: contact maps, SCMs and what is computed from them
    "contact": 2, "tgc": 2, "metrics": 2, "refine": 2, "headroom": 2,
    # 3: datasets
    "data": 3, "io": 3,
    # 4: what ClickDiff is: the losses, the networks, the diffusion process, the two modules; the generic loop
    "losses": 4, "models": 4, "train": 4,
    # 5: how it is run and measured
    "pipeline": 5, "evaluate": 5, "simulation": 5, "ablate": 5, "pipeline_bimanual": 5, "evaluate_bimanual": 5,
    # 6: what a person sees
    "viz": 6, "demo": 6, "notebook": 6,
    # 7: the command line
    "cli": 7, "model_commands": 7,
}


def _layer_of(module: str) -> tuple[str, int]:
    """'clickdiff_lite.data.features' -> ('data', 3)."""
    parts = module.split(".")
    assert parts[0] == "clickdiff_lite", module
    top = parts[1] if len(parts) > 1 else "__init__"
    assert top in LAYERS, f"clickdiff_lite.{top} has no layer in tests/test_layers.py::LAYERS: add it"
    return top, LAYERS[top]


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every clickdiff_lite import in ``path``."""
    rel = path.relative_to(PKG.parent).with_suffix("")
    pkg_parts = list(rel.parts[:-1])  # the package a relative import starts from
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg_parts[: len(pkg_parts) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
                if not node.module:  # from . import x: x is a submodule, or a name defined in the package
                    where = PKG.parent.joinpath(*name.split("."))
                    for a in node.names:
                        sub = (where / f"{a.name}.py").is_file() or (where / a.name).is_dir()
                        out.append((node.lineno, f"{name}.{a.name}" if sub else name))
                    continue
            else:
                name = node.module or ""
            if name.startswith("clickdiff_lite"):
                out.append((node.lineno, name))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith("clickdiff_lite")]
    return out


def _violations():
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        me = ".".join(path.relative_to(PKG.parent).with_suffix("").parts)
        top, mine = _layer_of(me if not me.endswith(".__init__") else me[: -len(".__init__")])
        for line, target in _imports(path):
            ttop, theirs = _layer_of(target)
            if ttop != top and theirs > mine and top != "__init__":
                bad.append(f"{path.relative_to(PKG.parent)}:{line} ({top}, layer {mine}) imports {target} "
                           f"({ttop}, layer {theirs})")
    return bad


def test_every_module_has_a_layer():
    for path in PKG.rglob("*.py"):
        me = ".".join(path.relative_to(PKG.parent).with_suffix("").parts)
        _layer_of(me)


def test_no_import_runs_up_the_layers():
    bad = _violations()
    assert not bad, "imports that run up the layers:\n" + "\n".join(bad)


def test_the_widget_imports_nothing_from_models():
    widget = PKG / "viz" / "widget.py"
    ups = [t for _, t in _imports(widget) if t.startswith("clickdiff_lite.models")]
    assert not ups, f"viz/widget.py imports {ups}: take a generate_fn (clickdiff_lite.pipeline builds one) instead"


def test_the_checker_sees_relative_and_lazy_imports(tmp_path):
    assert _layer_of("clickdiff_lite.data.features") == ("data", 3)
    got = dict((t, ln) for ln, t in _imports(PKG / "data" / "features.py"))
    assert "clickdiff_lite.objects" in got and "clickdiff_lite.contact" in got  # lazy imports inside functions
