"""The documentation site and the README: the site builds warning-free, its internal links resolve, every figure
comes from a script, and the README stays short with a usage example that runs."""

from __future__ import annotations

import html.parser
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
README = ROOT / "README.md"

pytest.importorskip("sphinx", reason="the docs extra (pip install cbf-gym[docs]) is not installed")


def _env() -> dict[str, str]:
    return {**os.environ, "MPLBACKEND": "Agg", "PYTHONHASHSEED": "0"}


def _make_figures():
    spec = importlib.util.spec_from_file_location("make_figures", DOCS / "scripts" / "make_figures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# --- README ----------------------------------------------------------------------------------------------------

def test_readme_is_short_and_starts_with_the_two_commands():
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    quickstart = text.split("## Quickstart", 1)[1].split("\n## ", 1)[0]
    block = quickstart.split("```bash", 1)[1].split("```", 1)[0]
    commands = [line.split("#")[0].strip() for line in block.splitlines()]
    assert [c for c in commands if c] == ["make demo", "make test"]


@pytest.mark.slow
def test_readme_usage_example_runs(tmp_path):
    text = README.read_text(encoding="utf-8")
    example = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    assert len(example.splitlines()) <= 20
    script = tmp_path / "example.py"
    script.write_text(example, encoding="utf-8")
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=_env(), capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "interventions" in done.stdout


# --- figures -----------------------------------------------------------------------------------------------------

_IMAGE_PATTERNS = (
    re.compile(r"!\[[^\]]*\]\(([^)\s]+)\)"),  # Markdown
    re.compile(r"<img[^>]*\bsrc=\"([^\"]+)\""),  # HTML in Markdown
    re.compile(r"^```\{(?:image|figure)\}\s+(\S+)", re.M),  # MyST directives
)


def _pages() -> list[Path]:
    skip = ("_build", "_autosummary", "jupyter_execute")
    return [README, *(p for p in DOCS.rglob("*.md") if not any(part in skip for part in p.parts))]


def test_every_figure_in_the_docs_is_written_by_a_script():
    figures = _make_figures()
    known = set(figures.FIGURES) | set(figures.OTHER_SCRIPTS)
    shown = set()
    for page in _pages():
        text = page.read_text(encoding="utf-8")
        for pattern in _IMAGE_PATTERNS:
            for ref in pattern.findall(text):
                if urlsplit(ref).scheme:
                    continue
                path = (page.parent / unquote(ref)).resolve()
                assert path.is_file(), f"{page.relative_to(ROOT)} shows {ref}, which does not exist"
                shown.add(path.relative_to(ROOT).as_posix())
    assert shown, "no figure found: the patterns are broken"
    unknown = sorted(shown - known)
    assert not unknown, f"figures no script is known to write (list them in docs/scripts/make_figures.py): {unknown}"
    # and nothing in docs/img is a hand-made leftover
    leftovers = sorted(p.relative_to(ROOT).as_posix() for p in (DOCS / "img").rglob("*") if p.is_file())
    assert set(leftovers) <= known, sorted(set(leftovers) - known)


@pytest.mark.slow
def test_make_figures_writes_every_figure(tmp_path):
    done = subprocess.run([sys.executable, str(DOCS / "scripts" / "make_figures.py"), "--root", str(tmp_path)],
                          cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    for rel in _make_figures().FIGURES:
        path = tmp_path / rel
        assert path.is_file() and path.stat().st_size > 500, rel
        if path.suffix == ".png":
            assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", rel


# --- the site ----------------------------------------------------------------------------------------------------

class _Links(html.parser.HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.hrefs: list[str] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if attrs.get("id"):
            self.ids.add(attrs["id"])
        if tag == "a" and attrs.get("href"):
            self.hrefs.append(attrs["href"])
        if tag == "img" and attrs.get("src"):
            self.hrefs.append(attrs["src"])


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The site built from docs/ with every warning an error (sphinx -W), into a temporary folder."""
    out = tmp_path_factory.mktemp("site")
    html_dir = out / "html"
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-E", "-q", "-b", "html",
           "-d", str(out / "doctrees"), str(DOCS), str(html_dir)]
    done = subprocess.run(cmd, cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"sphinx-build -W failed:\n{done.stderr[-6000:]}"
    return html_dir


@pytest.mark.slow
def test_docs_build_without_warnings_and_have_every_page(site):
    for page in ("index", "getting-started", "environment", "safety-filter", "safety", "throughput", "safe-rl",
                 "rl-tools", "paper", "results", "notebooks", "api", "changelog", "contributing",
                 "notebooks/01_paper_reproduction", "experiment/signals/results", "reports/stress"):
        assert (site / f"{page}.html").is_file(), page
    api = (site / "api.html").read_text(encoding="utf-8")
    assert "cbf_gym" in api and "agents" in api
    # the API reference is generated from the docstrings, recursively
    assert (site / "_autosummary" / "cbf_gym.envs.html").is_file()
    assert "UnicycleNavEnv" in (site / "environment.html").read_text(encoding="utf-8")
    assert "Unreleased" in (site / "changelog.html").read_text(encoding="utf-8")


@pytest.mark.slow
def test_docs_internal_links_resolve(site):
    parsed: dict[Path, _Links] = {}

    def parse(path: Path) -> _Links:
        if path not in parsed:
            links = _Links()
            links.feed(path.read_text(encoding="utf-8"))
            parsed[path] = links
        return parsed[path]

    broken = []
    for page in site.rglob("*.html"):
        if page.name in {"genindex.html", "search.html", "py-modindex.html"}:
            continue
        for href in parse(page).hrefs:
            url = urlsplit(href)
            if url.scheme or href.startswith(("//", "mailto:")) or "_static/" in url.path:
                continue
            target = (page.parent / unquote(url.path)).resolve() if url.path else page
            if not target.exists():
                broken.append(f"{page.relative_to(site)} -> {href}")
            elif url.fragment and target.suffix == ".html" and url.fragment not in parse(target).ids:
                broken.append(f"{page.relative_to(site)} -> {href} (no such anchor)")
    assert not broken, "\n".join(broken[:50])
