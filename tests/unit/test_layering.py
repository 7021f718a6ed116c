"""The layering of DESIGN.md: runtime stands alone, render never reaches into conformation,
speech builds on runtime alone."""

import ast
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FORBIDDEN_FOR_RUNTIME = ("conformation", "render", "talkinghead", "OpenImageIO", "av", "trimesh", "pyrender")


def runtime_modules():
    import runtime

    names = ["runtime"]
    for info in pkgutil.walk_packages(runtime.__path__, "runtime."):
        names.append(info.name)
    return names


def test_importing_all_of_runtime_loads_no_builder_renderer_or_heavy_io():
    modules = runtime_modules()
    assert {"runtime.package", "runtime.geometry.model"} <= set(modules)
    code = (
        "import importlib, json, sys\n"
        f"for name in {modules!r}: importlib.import_module(name)\n"
        f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {FORBIDDEN_FOR_RUNTIME!r})))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert json.loads(result.stdout.strip().splitlines()[-1]) == []


#: Network libraries of the live server: only its server and VMC modules may load them.
LIVE_LIBRARIES = ("websockets", "pythonosc")
LIVE_MODULES = ("runtime.live.server", "runtime.live.vmc")


def test_runtime_loads_network_libraries_only_in_the_live_server():
    modules = [m for m in runtime_modules() if m not in LIVE_MODULES]
    assert {"runtime.live", "runtime.live.protocol", "runtime.live.fanout"} <= set(modules)
    code = (
        "import importlib, json, sys\n"
        f"for name in {modules!r}: importlib.import_module(name)\n"
        "from runtime.live import Limits\n"
        f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {LIVE_LIBRARIES!r})))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert json.loads(result.stdout.strip().splitlines()[-1]) == []


def imported_top_level_names(package_dir):
    """Every top-level module name imported anywhere in a package's source files."""
    found = {}
    for path in sorted(Path(package_dir).rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                found.setdefault(name.split(".")[0], []).append(f"{path.relative_to(ROOT)}:{node.lineno}")
    return found


@pytest.mark.parametrize(
    "package, forbidden",
    [("runtime", ("conformation", "render", "speech", "talkinghead")),
     ("render", ("conformation", "speech", "talkinghead")),
     ("speech", ("conformation", "render", "talkinghead"))],
)
def test_no_forbidden_imports_even_inside_functions(package, forbidden):
    found = imported_top_level_names(ROOT / package)
    offenders = {name: where for name, where in found.items() if name in forbidden}
    assert offenders == {}
