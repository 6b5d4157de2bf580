"""The user guide (docs/guide/, issue 15): every picture it shows exists, is small and is made by
scripts/guide_images.py; every command it shows runs, in the order of its pages, from a scratch
folder that sees the repository's data and scripts (as a clean clone would). Lines that set the
machine up (scripts/setup.sh, scripts/test.sh, building the extension) are what CI itself runs
from a clean clone. A command ending in ``# exit N`` must exit with N."""
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
GUIDE = REPO / "docs" / "guide"
PAGES = ["README.md", "fx.md", "animator.md", "farm.md", "licensed-models.md"]  # farm after fx: independent
IMAGE = re.compile(r"!\[[^\]]*\]\(([^)\s]+)\)")
BLOCK = re.compile(r"```sh\n(.*?)```", re.S)
SET_UP = ("scripts/setup.sh", "scripts/test.sh", "source ", ".venv/bin/python scripts/build_extension.py")
MAX_BYTES = 200_000


def images_of(page: Path) -> list[Path]:
    return [(page.parent / m).resolve() for m in IMAGE.findall(page.read_text()) if not m.startswith("http")]


def commands(page: Path) -> list[tuple[str, int]]:
    """(command, expected exit status) of every line of the page's ``sh`` blocks."""
    out = []
    for block in BLOCK.findall(page.read_text()):
        for line in block.splitlines():
            line = line.strip()
            if not line or line.startswith("#") or line.startswith(SET_UP):
                continue
            status = re.search(r"#\s*exit (\d+)\s*$", line)
            out.append((line.split("  #")[0].strip(), int(status.group(1)) if status else 0))
    return out


def test_every_page_is_linked_and_every_picture_exists_and_is_small():
    pages = [GUIDE / p for p in PAGES]
    assert sorted(p.name for p in GUIDE.glob("*.md")) == sorted(PAGES)
    index = (GUIDE / "README.md").read_text()
    assert all(f"({p})" in index for p in PAGES[1:])
    shown = {img for page in pages + [REPO / "README.md"] for img in images_of(page)}
    assert shown, "the guide shows no picture"
    for img in shown:
        assert img.is_file(), f"{img} is referenced but missing"
        assert img.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and img.stat().st_size <= MAX_BYTES, img
    made = set((GUIDE / "images").glob("*.png"))
    assert made == shown, f"unused: {sorted(p.name for p in made - shown)}; missing: {sorted(p.name for p in shown - made)}"
    assert (GUIDE / "images" / "readme-before-after.png").resolve() in images_of(REPO / "README.md")


def test_the_readme_links_to_the_guide_at_its_top():
    top = (REPO / "README.md").read_text().split("## ")[0]
    assert "docs/guide/README.md" in top


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    """A folder where the guide's commands run: the repository's data and scripts beside them."""
    root = tmp_path_factory.mktemp("guide")
    for name in ("tests", "scripts", "python", "farm"):
        (root / name).symlink_to(REPO / name, target_is_directory=True)
    return root


def run(command: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    return subprocess.run(["bash", "-c", command], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize("page", PAGES)
def test_every_command_of_the_page_runs(page, scratch):
    shown = commands(GUIDE / page)
    if page == "README.md":
        assert shown == [], "the index only sets up (run by CI itself)"
        return
    assert shown, f"{page} shows no command"
    for command, status in shown:
        done = run(command, scratch)
        assert done.returncode == status, f"{page}: `{command}` exited {done.returncode}:\n{done.stderr[-2000:]}"


def test_the_guide_script_makes_every_picture(scratch):
    """scripts/guide_images.py, headless, makes the whole set again (the farm pictures from the demo
    the farm page's commands ran)."""
    out = scratch / "images"
    done = run(f"python scripts/guide_images.py --out {out} --work {scratch / 'work'} --demo out/guide/farm", scratch)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    made = sorted(p.name for p in out.glob("*.png"))
    assert made == sorted(p.name for p in (GUIDE / "images").glob("*.png"))
    assert all(p.stat().st_size <= MAX_BYTES for p in out.glob("*.png"))
