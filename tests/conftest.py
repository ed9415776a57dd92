"""Shared test set-up: the import path, and fixtures for the drawn scenes many files use.

The scenes come from tests/helpers.py (cached, arrays read-only), which a module can also import
by name where it needs a scene outside a fixture (in a parametrisation, a module constant).
"""

import sys
from pathlib import Path

import cv2
import pytest

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))  # `import helpers` also where pytest's rootdir is not tests/
# the window-by-window implementation of the paper, the oracle the fast path is checked against
sys.path.insert(0, str(HERE / "detector" / "paper"))

import helpers  # noqa: E402  (after the path is set)


@pytest.fixture(scope="session")
def demo_scene():
    """The built-in example (`draw.demo_scene()`, 640x480): three tubes, three crossings."""
    return helpers.demo_scene()


@pytest.fixture(scope="session")
def x_crossing():
    """`draw.x_crossing` built once per set of arguments: `x_crossing()`, `x_crossing((200, 160), length=150)`."""
    return helpers.x_crossing


@pytest.fixture(scope="session")
def scene_files(tmp_path_factory):
    """A folder with the demo scene (demo.png) and the default x crossing (x.png), written once.
    Tests read them; what a test writes goes to its own tmp_path."""
    folder = tmp_path_factory.mktemp("scenes")
    assert cv2.imwrite(str(folder / "demo.png"), helpers.demo_scene().image)
    assert cv2.imwrite(str(folder / "x.png"), helpers.x_crossing().image)
    return folder


@pytest.fixture(scope="session")
def demo_image_path(scene_files):
    """demo.png: `draw.demo_scene()` as a PNG."""
    return scene_files / "demo.png"


@pytest.fixture(scope="session")
def x_image_path(scene_files):
    """x.png: `draw.x_crossing()` as a PNG."""
    return scene_files / "x.png"
