"""--version, python -m tangle_viz, and what `detect --help` lists (issue 19)."""

import subprocess
import sys

import detector
from detector.common.color import NAMED_COLORS
from helpers import REPO, repo_env
from tangle_viz import __version__
from tangle_viz.cli import main


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "tangle_viz", *args], cwd=REPO, capture_output=True, text=True, env=repo_env()
    )


def test_version_is_the_package_version(capsys):
    assert main(["--version"]) == 0
    out = capsys.readouterr().out
    assert out == f"tangle-viz {__version__}\n"
    assert __version__[0].isdigit() and "unknown" not in __version__
    assert main(["-V"]) == 0


def test_python_dash_m_runs_the_command_line():
    r = run("--version")
    assert (r.returncode, r.stdout, r.stderr) == (0, f"tangle-viz {__version__}\n", "")
    r = run("nosuch")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "unknown command" in r.stderr


def test_detect_help_lists_the_methods_and_the_colour_names(capsys):
    try:
        main(["detect", "--help"])
    except SystemExit as e:
        assert e.code == 0
    out = " ".join(capsys.readouterr().out.split())  # argparse wraps lines
    for m in detector.METHODS:
        assert m in out
    for name in NAMED_COLORS:
        assert name in out
