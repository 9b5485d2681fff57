"""The import graph of pico_dist against its layers: one table (`ALLOWED`) of the pico_dist packages each package
may import, read from the data-flow rule (files → data → model → losses/metrics → train loop → tracking; no module
reaches backwards) and stated again in each package's docstring.

The graph is read statically (``ast``: every ``import`` of every module, those inside functions and
``TYPE_CHECKING`` blocks included), so a back-reach anywhere fails here, not only one that runs at import time.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "pico_dist"

#: The layers, lowest first (`pico_dist`'s docstring lists them in this order).
ORDER = (
    "foundation",
    "data",
    "model",
    "losses/metrics",
    "runtime",
    "tracking",
    "train loop",
    "export",
    "sweep",
    "entry points",
)

#: Each package (or top-level module) of pico_dist -> its layer.
LAYER = {
    "arguments": "foundation",
    "choices": "foundation",
    "constants": "foundation",
    "errors": "foundation",
    "io": "foundation",
    "geometry": "foundation",
    "data": "data",
    "synth": "data",
    "models": "model",
    "detect": "model",
    "losses": "losses/metrics",
    "metrics": "losses/metrics",
    "reports": "losses/metrics",
    "infer": "runtime",
    "tracking": "tracking",
    "train": "train loop",
    "export": "export",
    "sweep": "sweep",
    "cli": "entry points",
    "__main__": "entry points",
}

#: The table: each package (or top-level module) -> the pico_dist packages it imports, exactly.
ALLOWED: dict[str, set[str]] = {
    "arguments": set(),
    "choices": set(),
    "constants": set(),
    "errors": set(),
    "io": set(),
    "geometry": set(),
    "data": {"choices", "constants", "geometry", "io"},
    "synth": {"constants", "data", "io"},
    "models": {"geometry"},
    "detect": {"data", "io"},
    "losses": {"choices", "geometry"},
    "metrics": {"geometry"},
    "reports": {"metrics"},
    "infer": {"data", "detect", "geometry"},
    "tracking": {"errors"},
    "train": {
        "choices",
        "data",
        "detect",
        "errors",
        "geometry",
        "infer",
        "io",
        "losses",
        "metrics",
        "models",
        "reports",
        "tracking",
    },
    "export": {"data", "detect", "geometry", "infer", "io", "metrics", "models", "tracking", "train"},
    "sweep": {"arguments", "data", "errors", "io", "losses", "reports", "synth", "tracking", "train"},
    "cli": {"arguments", "constants", "data", "detect", "errors", "export", "infer", "synth", "tracking", "train"},
    "__main__": {"cli"},
}

#: The imports between two packages of one layer, and why each is not a reach backwards.
SAME_LAYER = {
    ("synth", "data"): "the writer summarises what it wrote with the reader's summary (`pico_dist.data.summary`)",
    ("reports", "metrics"): "the reports lay out `PoseMetrics`",
    ("__main__", "cli"): "``python -m pico_dist`` is ``pico-dist``",
}

#: What ``import pico_dist.reports`` must not import (the report tools run where the training stack is absent).
NOT_IMPORTED_BY_REPORTS = (
    "torch",
    "cv2",
    "shapely",
    "matplotlib",
    "pico_dist.data",
    "pico_dist.losses",
    "pico_dist.train",
)


def _node(path: Path) -> str | None:
    """The package (or top-level module) a file of pico_dist belongs to; None for ``pico_dist/__init__.py``."""
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    if parts == ("__init__",):
        return None
    return parts[0]


def _module_name(path: Path) -> str:
    parts = ("pico_dist", *path.relative_to(PACKAGE).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, dotted module) of every import in ``path``; ``from pico_dist import x`` gives ``pico_dist.x``, relative
    imports are resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = _module_name(path) if path.name == "__init__.py" else _module_name(path).rpartition(".")[0]
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            if module == "pico_dist":
                found += [(node.lineno, f"pico_dist.{alias.name}") for alias in node.names]
            else:
                found.append((node.lineno, module))
    return found


def import_graph() -> tuple[dict[str, set[str]], dict[tuple[str, str], list[str]]]:
    """(package -> the packages it imports, (package, imported) -> where), over every module of pico_dist."""
    graph: dict[str, set[str]] = {}
    where: dict[tuple[str, str], list[str]] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        source = _node(path)
        if source is None:
            continue
        graph.setdefault(source, set())
        for line, module in _imported_modules(path):
            parts = module.split(".")
            if parts[0] != "pico_dist" or len(parts) < 2 or parts[1] == source:
                continue
            graph[source].add(parts[1])
            where.setdefault((source, parts[1]), []).append(f"{path.relative_to(PACKAGE.parent)}:{line} {module}")
    return graph, where


def packages() -> list[str]:
    return sorted(p.parent.name for p in PACKAGE.glob("*/__init__.py"))


def test_every_package_is_in_the_table() -> None:
    graph, _ = import_graph()
    assert set(graph) == set(ALLOWED) == set(LAYER)


def test_the_imports_are_the_table() -> None:
    """A new import between packages fails here until the table (and the package's docstring) says it may."""
    graph, where = import_graph()
    unexpected = {(s, t): where[(s, t)] for s in graph for t in sorted(graph[s] - ALLOWED.get(s, set()))}
    assert not unexpected, f"imports the table does not allow: {unexpected}"
    unused = {s: sorted(ALLOWED[s] - graph.get(s, set())) for s in ALLOWED if ALLOWED[s] - graph.get(s, set())}
    assert not unused, f"allowed imports no module makes (remove them from the table and the docstrings): {unused}"


def test_the_table_reaches_no_layer_above_and_only_listed_ones_beside() -> None:
    rank = {layer: i for i, layer in enumerate(ORDER)}
    assert set(LAYER.values()) <= set(ORDER)
    for source, targets in ALLOWED.items():
        for target in targets:
            assert rank[LAYER[target]] <= rank[LAYER[source]], f"{source} ({LAYER[source]}) reaches up to {target}"
            if LAYER[target] == LAYER[source]:
                assert (source, target) in SAME_LAYER, f"{source} -> {target}: same layer, not in SAME_LAYER"
    assert set(SAME_LAYER) <= {(s, t) for s, ts in ALLOWED.items() for t in ts}


def _docstring_statement(doc: str) -> tuple[str, set[str]]:
    text = " ".join(doc.split())
    match = re.search(r"Layer: (?P<layer>[^.]+)\. May import: (?P<imports>[^.]+)\.", text)
    assert match, "no 'Layer: <layer>. May import: <packages>.' statement"
    imports = match["imports"].strip()
    return match["layer"].strip(), set() if imports == "nothing" else {p.strip() for p in imports.split(",")}


@pytest.mark.parametrize("package", packages())
def test_each_package_docstring_states_its_layer_and_imports(package: str) -> None:
    doc = ast.get_docstring(ast.parse((PACKAGE / package / "__init__.py").read_text()))
    assert doc, f"pico_dist.{package} has no docstring"
    layer, imports = _docstring_statement(doc)
    assert layer == LAYER[package]
    assert imports == ALLOWED[package]


def test_the_package_docstring_lists_the_layers_in_order() -> None:
    doc = ast.get_docstring(ast.parse((PACKAGE / "__init__.py").read_text()))
    listed = re.findall(r"^\d+\. (?P<layer>[^:]+): (?P<members>.*)$", doc, flags=re.M)
    assert tuple(layer for layer, _ in listed) == ORDER
    for layer, members in listed:
        named = set(re.findall(r"`+(\w+)`+", members))
        assert {p for p, lay in LAYER.items() if lay == layer} <= named, layer


def test_reports_import_no_torch_cv2_shapely_or_matplotlib() -> None:
    """In a fresh interpreter: the report tools run without the training stack."""
    code = f"import sys, pico_dist.reports; print(','.join(m for m in {NOT_IMPORTED_BY_REPORTS!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout.strip()
    assert out == "", f"import pico_dist.reports imported {out}"


#: What loading a job config must not import: a config error is reported in a fraction of a second, before
#: ``train.py`` (or a sweep, or ``pico-dist``) loads the training stack. The preflight reads the data set (OpenCV)
#: but loads no torch.
NOT_IMPORTED_BY_THE_CONFIG = ("torch", "torchvision", "cv2", "shapely", "pico_dist.models", "pico_dist.train.loop")


def test_a_job_config_and_its_preflight_fail_without_torch(tmp_path: Path) -> None:
    """In a fresh interpreter: every config of the repository loads, a bad one raises its `ConfigError`, and the
    run's preflight (`pico_dist.train.preflight`) refuses a missing data folder, with none of
    `NOT_IMPORTED_BY_THE_CONFIG` imported."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("data: {image_size: 33}\n")
    configs = sorted(str(p) for p in (PACKAGE.parent / "configs").glob("*.yaml"))
    code = (
        "import sys\n"
        "from pico_dist.train.config import ConfigError, load_config\n"
        f"for path in {configs!r}: load_config(path)\n"
        f"try: load_config({str(bad)!r})\n"
        "except ConfigError as e: print('refused:', e)\n"
        f"print(','.join(m for m in {NOT_IMPORTED_BY_THE_CONFIG!r} if m in sys.modules))\n"
        "from pico_dist.train.preflight import preflight\n"
        f"try: preflight(load_config({configs[0]!r}, ['data.root={tmp_path / 'nowhere'}', 'tracking.enabled=false']))\n"
        "except Exception as e: print('refused:', e)\n"
        f"print(','.join(m for m in {NOT_IMPORTED_BY_THE_CONFIG!r} if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout.splitlines()
    assert len(configs) >= 5 and out[0].startswith("refused: data.image_size: must be a multiple of 32"), out
    assert out[1] == "", f"loading a job config imported {out[1]}"
    assert out[2].startswith(f"refused: {tmp_path / 'nowhere'}: data folder does not exist"), out
    assert "torch" not in out[3].split(","), f"the preflight (which reads the data set) imported {out[3]}"


def test_the_commands_refuse_what_needs_no_torch_without_loading_it(synth_root, tmp_path: Path) -> None:
    """In a fresh interpreter, `pico-dist evaluate` with a missing checkpoint or split, `export --checkpoint` into a
    folder it did not create and `train-detector` on a missing split each end with their one-line error before
    torch is imported (each in well under a second, against the seconds torch's stack takes to load)."""
    ckpt = tmp_path / "best.pt"
    ckpt.write_bytes(b"a file; what it holds is checked after torch loads")
    (tmp_path / "theirs").mkdir()
    (tmp_path / "theirs" / "notes.txt").write_text("not ours")
    data = str(synth_root)
    commands = [
        ["evaluate", "--checkpoint", str(tmp_path / "missing.pt"), "--data", data],
        ["evaluate", "--checkpoint", str(ckpt), "--data", data, "--splits", "TEST", "NOPE"],
        ["export", "--checkpoint", str(ckpt), "--out", str(tmp_path / "theirs")],
        ["train-detector", "--data", data, "--out", str(tmp_path / "det"), "--splits", "NOPE"],
    ]
    code = (
        "import sys\n"
        "from pico_dist.cli import main\n"
        f"for argv in {commands!r}:\n"
        "    print('exit', main(argv), flush=True)\n"
        "print('torch' in sys.modules)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error: ")]
    assert proc.stdout.splitlines() == ["exit 1"] * 4 + ["False"], (proc.stdout, proc.stderr[-2000:])
    assert errors == [
        f"error: {tmp_path / 'missing.pt'}: checkpoint does not exist",
        f"error: {synth_root}/LND/NOPE: split folder does not exist (found: TEST, TEST_OCC, TRAIN)",
        f"error: {tmp_path / 'theirs'}: exists and is not empty; pico-dist export writes only into a new or empty "
        "folder (--overwrite replaces it)",
        f"error: {synth_root}/LND/NOPE: split folder does not exist (found: TEST, TEST_OCC, TRAIN)",
    ], proc.stderr[-2000:]
