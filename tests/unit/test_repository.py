"""The repository as a newcomer meets it: self-contained, layered, and its README commands valid."""
import ast
import re
import shlex
from pathlib import Path

import pytest

from smamuscle import catalog
from smamuscle.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "smamuscle"
#: what a user reads: docs, models, the package's docstrings, scripts, the golden regeneration
READ_BY_USERS = sorted({*ROOT.glob("*.md"), *ROOT.glob("docs/*"), *ROOT.glob("models/*"), *ROOT.rglob("scenarios/**/*"),
                        *PACKAGE.rglob("*.py"), *ROOT.glob("tests/golden/*.py"), ROOT / "pyproject.toml",
                        ROOT / ".ci" / "run"})
TEXT = [p for p in READ_BY_USERS if p.suffix in {".md", ".py", ".xml", ".toml", ""} and p.is_file()]
DOCUMENT = re.compile(r"[\w./-]*\w\.md\b")
REPO_PATH = re.compile(r"(?<![\w/.])(?:models|docs|tests|scenarios|smamuscle|\.ci)/[\w./-]*[\w/]")
#: paths every Linux machine has (kernel interfaces, X11's socket folder), not paths of this machine
KERNEL_INTERFACES = ("/proc/", "/sys/", "/dev/", "/tmp/.X11-unix")
#: names that look like paths but are not files (the Gymnasium environment id)
NOT_PATHS = {"smamuscle/Recruitment-v0"}
ABSOLUTE = re.compile(r"(?:^|[\s`\"'(=])(/(?:[A-Za-z_][\w.-]*/)+[\w.-]*)|[A-Za-z]:\\\\[\w\\]")


def _exists(name: str, source: Path) -> bool:
    return any((base / name).exists() for base in (ROOT, source.parent))


@pytest.mark.parametrize("path", TEXT, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_document_and_file_named_exists_and_no_path_is_absolute(path):
    text = path.read_text()
    missing = [m.group(0) for m in DOCUMENT.finditer(text) if not _exists(m.group(0), path)]
    missing += [m.group(0) for m in REPO_PATH.finditer(text)
                if text[m.end():m.end() + 1] not in "<*{" and m.group(0) not in NOT_PATHS
                and not _exists(m.group(0).rstrip("."), path)]
    assert not missing, f"{path.relative_to(ROOT)} names files that are not in the repository: {missing}"
    absolute = [m.group(0).strip() for m in ABSOLUTE.finditer(text)
                if not m.group(0).strip(" `\"'(=").startswith(KERNEL_INTERFACES)]
    assert not absolute, f"{path.relative_to(ROOT)} contains absolute paths: {absolute}"


def _module_imports(path: Path) -> set[str]:
    """The smamuscle modules ``path`` imports at module level (not inside functions)."""
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    found = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
            module = f"{base}.{node.module}" if node.module else base
            found |= {module} if node.module else {f"{base}.{a.name}" for a in node.names}
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module]
            found |= {n for n in names if n.startswith("smamuscle")}
    modules = {".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
               for p in PACKAGE.rglob("*.py")}
    return {m for m in found if m in modules}


GRAPH = {".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"): _module_imports(p)
         for p in PACKAGE.rglob("*.py")}


def test_no_import_cycle():
    done, stack = set(), []

    def visit(module):
        if module in stack:
            pytest.fail("import cycle: " + " -> ".join(stack[stack.index(module):] + [module]))
        if module not in done:
            stack.append(module)
            for imported in GRAPH[module]:
                visit(imported)
            stack.pop()
            done.add(module)
    for module in GRAPH:
        visit(module)


def test_every_arrow_points_down():
    """The core never imports the MuJoCo boundary or the visualisation at module level, the
    physics never imports the visualisation, and nothing imports the CLI."""
    for module, imports in GRAPH.items():
        core = module.count(".") == 1 and module != "smamuscle.cli"
        for imported in imports:
            assert imported != "smamuscle.cli", module
            assert not (core and imported.startswith(("smamuscle.physics", "smamuscle.viz"))), (module, imported)
            assert not (module.startswith("smamuscle.physics") and imported.startswith("smamuscle.viz")), module


@pytest.mark.parametrize("script", sorted([*ROOT.glob("scenarios/*.py"), *ROOT.glob("docs/*.py")]),
                         ids=lambda p: p.name)
def test_scripts_use_public_functions_only(script):
    for node in ast.walk(ast.parse(script.read_text())):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("smamuscle"):
            assert node.module != "smamuscle.cli", f"{script.name} imports the CLI's internals"
            private = [a.name for a in node.names if a.name.startswith("_")]
            assert not private, f"{script.name} imports private names {private}"


def _readme_commands():
    """The smamuscle commands of the README's and the docs' bash blocks."""
    text = "\n".join(p.read_text() for p in [ROOT / "README.md", *sorted(ROOT.glob("docs/*.md"))])
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        for line in block.splitlines():
            line = line.split(" #")[0].strip()
            for part in line.split("&&"):
                words = shlex.split(part.strip())
                if words and words[0].endswith("smamuscle"):
                    yield words


@pytest.mark.parametrize("words", list(_readme_commands()), ids=" ".join)
def test_readme_commands_parse_and_name_real_scenarios_and_parameters(words):
    assert words[0] in ("smamuscle", ".venv/bin/smamuscle"), words
    args = build_parser().parse_args(words[1:])
    if getattr(args, "scenario", None):
        catalog.load(args.scenario).with_settings(args.settings)


def test_readme_shows_both_setup_commands_and_the_test_command():
    readme = (ROOT / "README.md").read_text()
    assert ".venv/bin/smamuscle run sma-kalman --rrd sma-kalman.rrd" in readme
    assert "pip install '.[test,dask,gym,fast]' && .venv/bin/pytest" in readme      # what .ci/run runs
    assert "'.[test,dask,gym,fast]'" in (ROOT / ".ci" / "run").read_text()


def _module_constants(path: Path) -> set[str]:
    names = set()
    for node in ast.parse(path.read_text()).body:
        targets = node.targets if isinstance(node, ast.Assign) else []
        targets += [node.target] if isinstance(node, ast.AnnAssign) else []
        for target in targets:
            for name in ast.walk(target):
                if isinstance(name, ast.Name) and re.fullmatch(r"[A-Z][A-Z0-9_]*", name.id):
                    names.add(name.id)
    return names


def test_no_dead_constant():
    """Every module-level constant of the package is read somewhere: code, tests, scripts or docs."""
    corpus = "\n".join(p.read_text() for p in [*PACKAGE.rglob("*.py"), *ROOT.glob("tests/**/*.py"),
                                                *ROOT.glob("scenarios/**/*.py"), *ROOT.glob("docs/*.md"),
                                                ROOT / "README.md"])
    dead = [f"{path.relative_to(ROOT)}: {name}" for path in sorted(PACKAGE.rglob("*.py"))
            for name in sorted(_module_constants(path)) if len(re.findall(rf"\b{name}\b", corpus)) < 2]
    assert not dead, f"constants nothing reads: {dead}"
