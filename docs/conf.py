"""Sphinx configuration of the cbf-gym documentation site (``make docs``).

Sphinx + furo + MyST (Markdown pages, notebooks through myst-nb) + napoleon (our Google-style docstrings): the
stack Gymnasium's site uses. Every warning is fatal in the build (``-W``), so a broken cross-reference, a page
missing from the toctree or a docstring that does not parse fails ``make docs`` and ``tests/test_docs.py``.
"""

from __future__ import annotations

import os
import re
import sys
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MPLBACKEND", "Agg")

project = "cbf-gym"
author = "cbf-gym developers"
copyright = "cbf-gym developers, MIT licence"
try:
    release = metadata.version("cbf-gym")
except metadata.PackageNotFoundError:  # building from a checkout that was never installed
    release = "unknown"
version = release

extensions = [
    "myst_nb",  # MyST Markdown pages and the notebooks (it includes myst_parser)
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.intersphinx",
]

# .rst first: autosummary writes its generated stubs with the first suffix, and its templates are reST
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = [
    "_build",
    "scripts",
    "**/.ipynb_checkpoints",
    # files of the experiment folders that are data, not pages
    "experiment/signals/records",
    "experiment/signals/anatomy",
]
templates_path = ["_templates"]

# --- MyST ------------------------------------------------------------------------------------------------------
myst_enable_extensions = ["colon_fence", "dollarmath", "amsmath", "deflist", "attrs_inline"]
myst_heading_anchors = 3  # "[...](page.md#a-heading)" links are checked like any other reference
# the notebooks are committed without outputs and executed by tests/test_notebooks.py, never by the docs build
nb_execution_mode = "off"
nb_merge_streams = True

# --- autodoc / autosummary / napoleon ----------------------------------------------------------------------------
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "show-inheritance": True, "member-order": "bysource"}
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented"
autodoc_class_signature = "separated"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
napoleon_attr_annotations = True
# "Attributes:" as fields of the class, not as attribute entries: NamedTuple and dataclass fields are documented by
# autodoc too, and two entries for one name are a duplicate-object warning
napoleon_use_ivar = True
autodoc_mock_imports: list[str] = []
nitpicky = False
# objects (classes, functions) stay out of the toctrees: with them every page resolves a ~3000-entry navigation tree
# and writing the site takes 4x longer
toc_object_entries = False

intersphinx_mapping: dict[str, tuple[str, None]] = {}  # no network in the build: external names stay plain text

# --- HTML --------------------------------------------------------------------------------------------------------
html_theme = "furo"
html_title = f"cbf-gym {release}"
html_static_path = ["_static"]
html_css_files = ["custom.css"]
html_theme_options = {
    "source_repository": "",
    "navigation_with_keys": True,
}
html_show_sourcelink = False
pygments_style = "friendly"
pygments_dark_style = "monokai"


# --- Gymnasium's docstring convention --------------------------------------------------------------------------
# Our env docstrings follow Gymnasium classic_control: "## Description / ## Action Space / ..." headings and
# Markdown pipe tables inside an otherwise reStructuredText (Google-style) docstring. reST reads neither, so they
# are rewritten here before napoleon sees them: a heading becomes a rubric, a pipe table a list-table (rows whose
# first cell is empty continue the row above, as in the observation table).
_HEADING = re.compile(r"^(\s*)#{2,4}\s+(.+?)\s*$")
_TABLE_RULE = re.compile(r"^\s*\|?\s*:?-{3,}:?\s*(\|\s*:?-{3,}:?\s*)*\|?\s*$")


def _is_table_start(lines: list[str], i: int) -> bool:
    return lines[i].strip().startswith("|") and i + 1 < len(lines) and bool(_TABLE_RULE.match(lines[i + 1]))


def _cells(line: str) -> list[str]:
    cells = [c.strip() for c in line.strip().strip("|").split("|")]
    # "+ 0, 1" (an offset) would start a bullet list inside the cell
    return [f"\\{c}" if c[:2] in ("+ ", "- ", "* ") else c for c in cells]


def _convert_table(block: list[str], indent: str) -> list[str]:
    header, rows = _cells(block[0]), []
    for line in block[2:]:
        cells = _cells(line)
        cells += [""] * (len(header) - len(cells))
        if rows and not cells[0]:
            rows[-1] = [f"{a} {b}".strip() for a, b in zip(rows[-1], cells, strict=False)]
        else:
            rows.append(cells)
    out = [f"{indent}.. list-table::", f"{indent}   :header-rows: 1", ""]
    for row in [header, *rows]:
        for k, cell in enumerate(row):
            out.append(f"{indent}   {'* -' if k == 0 else '  -'} {cell or '..'}")
    return [*out, ""]


_LITERAL = re.compile(r"(``.+?``)")


def _escape_bars(line: str) -> str:
    """Escape ``|`` outside inline literals: our docstrings write absolute values and norms as |x|, ‖x‖."""
    if line.lstrip().startswith(("| ", "+")):  # a reST line block or grid table: leave it to reST
        return line
    parts = _LITERAL.split(line)
    return "".join(p if k % 2 else p.replace("|", r"\|") for k, p in enumerate(parts))


def gymnasium_sections(app, what, name, obj, options, lines: list[str]) -> None:
    """Rewrite Markdown headings and pipe tables of a docstring into reST, in place; escape |x| (not a substitution)."""
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = _escape_bars(lines[i]) if not _is_table_start(lines, i) else lines[i]
        m = _HEADING.match(line)
        if m:
            out += [f"{m.group(1)}.. rubric:: {m.group(2)}", ""]
            i += 1
            continue
        if _is_table_start(lines, i):
            indent = line[: len(line) - len(line.lstrip())]
            j = i + 2
            while j < len(lines) and lines[j].strip().startswith("|"):
                j += 1
            if out and out[-1].strip():
                out.append("")
            out += _convert_table(lines[i:j], indent)
            i = j
            continue
        out.append(line)
        i += 1
    lines[:] = out


# The experiment folders hold the reports that agents.experiment / agents.collect write (results.md); they start
# with a sentence, not a heading, and are rewritten on every run, so their page title is given here.
REPORT_TITLES = {
    "experiment/results": "Safe-RL experiment, reduced run (2026-12-15): full table",
    "experiment/signals/results": "Second round (2026-12-16): full table",
    "experiment/ppo_horizon_400k/results": "PPO through the horizon layer, 400k steps",
    "experiment/previous_ppo_500k/results": "Previous run: PPO through the one-step filter, 500k steps",
    "experiment_300k/results": "Earlier run: PPO through the one-step filter, 300k steps",
    "experiment/lagrangian/results": "Intervention budget (Lagrangian, 2026-12-17): full table",
    "experiment/lagrangian/nofilter/results": "Lagrangian baseline without a filter, 300k steps: full table",
    "experiment/lagrangian/nofilter_2m/results": "Lagrangian baseline without a filter, 2M steps: full table",
    "experiment/lagrangian/nofilter_lr1/results": "Lagrangian baseline without a filter, lagrangian-lr 1.0: full table",
    "experiment/level2/results": "Level-2 training, residual PPO with an intervention budget: full table",
    "experiment/level2_1m/results": "Level-2 training, 1M steps: full table",
    "experiment/offpolicy_budget/results": "SAC and TD3 with an intervention budget: full table",
    "experiment/level2_budget020/results": "Level-2 training, residual PPO, intervention budget 0.20: full table",
    "experiment/level2_budget020_scale025/results": "Level-2 training, residual scale 0.25, budget 0.20: full table",
    "experiment/level2_budget015_lr03/results": "Level-2 training, budget 0.15, lagrangian-lr 0.3: full table",
    "experiment/ppo_budget_warm/results": "PPO, intervention budget 0.10 with a 150k-step warm-up: full table",
    "experiment/sac_budget_warm/results": "SAC, intervention budget 0.07, 75k-step warm-up, lagrangian-lr 0.5: "
                                          "full table",
    "experiment/level2_budget015_scale025_lr03/results": "Level-2 training, residual scale 0.25, budget 0.15, "
                                                         "lagrangian-lr 0.3: full table",
    "experiment/sac_budget_300k/results": "SAC with an intervention budget, 300k steps: full table",
    "experiment/sac_budget_300k_lr03/results": "SAC, intervention budget, 300k steps, lagrangian-lr 0.3: full table",
    "experiment/sac_budget_300k_lr03_d007/results": "SAC, intervention budget 0.07, 300k steps, lagrangian-lr 0.3: "
                                                    "full table",
    "experiment/td3_budget_300k/results": "TD3, intervention budget, 300k steps: full table",
    "experiment/td3_budget_warm/results": "TD3, intervention budget 0.07, 75k-step warm-up, lagrangian-lr 0.5, "
                                          "500k steps: full table",
    "experiment/offpolicy_budget/lr05/results": "SAC and TD3, intervention budget, lagrangian-lr 0.5: full table",
    "experiment/offpolicy_baselines/results": "SAC-Lagrangian (no filter) and residual SAC with the budget: full table",
}


def report_title(app, docname: str, source: list[str]) -> None:
    """Give a generated report without a heading its title (the file itself stays as its script wrote it)."""
    if docname in REPORT_TITLES and not source[0].lstrip().startswith("#"):
        source[0] = f"# {REPORT_TITLES[docname]}\n\n{source[0]}"


def setup(app):  # noqa: D103 (Sphinx's entry point)
    app.connect("autodoc-process-docstring", gymnasium_sections)
    app.connect("source-read", report_title)
    return {"parallel_read_safe": True}
