"""A release a user can install: ``python -m build`` gives a wheel and an sdist that ``twine check`` accepts, and the
wheel, installed into a fresh virtual environment with no repository beside it, imports, registers the ids, steps a
``Safe`` id, finds its package data and reports version 0.2.0.

The fresh venv gets the wheel with ``--no-deps``; its dependencies (gymnasium, numpy, numba, ...) come from the
running interpreter's site-packages through a ``.pth`` line, so the test needs no network. Neither the repository nor
its editable install is on that venv's path: the cbf_gym it imports is the wheel's.
"""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import tarfile
import textwrap
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
VERSION = "0.2.0"

pytest.importorskip("build", reason="the dev extra (build, twine) is not installed")
pytest.importorskip("twine", reason="the dev extra (build, twine) is not installed")


def _run(cmd: list[str], cwd: Path, **kw) -> subprocess.CompletedProcess[str]:
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=600, **kw)
    assert done.returncode == 0, f"{' '.join(cmd)} failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> Path:
    """sdist, then the wheel built from the sdist (as ``python -m build`` does), without build isolation."""
    out = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "build", "--no-isolation", "--outdir", str(out), str(ROOT)], cwd=ROOT)
    return out


def _one(dist: Path, pattern: str) -> Path:
    found = sorted(dist.glob(pattern))
    assert len(found) == 1, (pattern, [p.name for p in dist.iterdir()])
    return found[0]


@pytest.mark.slow
def test_build_gives_a_wheel_and_an_sdist_that_twine_accepts(dist):
    wheel = _one(dist, f"cbf_gym-{VERSION}-py3-none-any.whl")
    sdist = _one(dist, f"cbf_gym-{VERSION}.tar.gz")
    _run([sys.executable, "-m", "twine", "check", "--strict", str(wheel), str(sdist)], cwd=dist)
    names = set(zipfile.ZipFile(wheel).namelist())
    for data in ("cbf_gym/py.typed", "agents/configs/ppo.yaml", "agents/configs/zoo/ppo.yml",
                 "agents/configs/sweeps/issue12_full.yaml"):
        assert data in names, data
    assert not any(n.startswith(("tests/", "benchmarks/", "docs/", "notebooks/")) for n in names)
    with tarfile.open(sdist) as tar:
        members = {m.name.split("/", 1)[1] for m in tar.getmembers() if "/" in m.name}
    assert {"README.md", "LICENSE", "pyproject.toml", "cbf_gym/__init__.py"} <= members


CHECK = textwrap.dedent(
    """
    import importlib.metadata
    import importlib.resources
    import sys
    from pathlib import Path

    import gymnasium as gym

    import cbf_gym

    here = Path(cbf_gym.__file__).resolve()
    assert Path(sys.prefix).resolve() in here.parents, f"cbf_gym imported from {here}, not from the fresh venv"
    assert importlib.metadata.version("cbf-gym") == "{version}", importlib.metadata.version("cbf-gym")

    env = gym.make("cbf_gym/SafeUnicycleNav-v0")
    obs, info = env.reset(seed=0)
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert "filter_intervened" in info and obs.shape == env.observation_space.shape
    assert {"cbf_gym/UnicycleNav-v0", "cbf_gym/SafePaperStatic-v0"} <= set(gym.registry)

    configs = importlib.resources.files("agents") / "configs"
    yamls = sorted(p.name for p in configs.iterdir() if p.name.endswith(".yaml"))
    assert {"ppo.yaml", "sac.yaml", "td3.yaml"} <= set(yamls), yamls
    assert (configs / "zoo" / "ppo.yml").is_file() and (configs / "sweeps" / "residual.yaml").is_file()

    import agents.pretrained  # the shipped agents, found from the installed package

    shipped = agents.pretrained.available()
    assert shipped == {shipped}, shipped
    for name in shipped:
        assert agents.pretrained.model_path(name).is_file() and agents.pretrained.manifest(name)
    print(cbf_gym.__version__)
    """
)


@pytest.mark.slow
def test_wheel_installs_into_a_fresh_venv_and_runs_without_the_repository(dist, tmp_path):
    wheel = _one(dist, f"cbf_gym-{VERSION}-py3-none-any.whl")
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=tmp_path)
    python = venv / "bin" / "python"
    # the dependencies: this interpreter's site-packages, appended after the venv's own (so the wheel wins);
    # the .pth files in there (the repository's editable install) are not processed from a .pth line
    purelib = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                        cwd=tmp_path).stdout.strip())
    (purelib / "_deps_from_test.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index",
          "--quiet", str(wheel)], cwd=tmp_path)
    work = tmp_path / "elsewhere"  # no repository beside it
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in {"PYTHONPATH", "VIRTUAL_ENV"}}
    env["MPLBACKEND"] = "Agg"
    shipped = sorted(p.name[: -len(".manifest.json")] for p in (ROOT / "agents" / "pretrained").glob("*.manifest.json")
                     if p.with_name(p.name.replace(".manifest.json", ".zip")).is_file())
    check = CHECK.replace("{version}", VERSION).replace("{shipped}", repr(shipped))
    done = _run([str(python), "-c", check], cwd=work, env=env)
    assert done.stdout.strip().splitlines()[-1] == VERSION, done.stdout
