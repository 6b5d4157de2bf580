"""The repository stands alone: a clone has no sibling ``shared/`` folder, so no tracked file may
point there, and the open body's committed assets must stay byte for byte what they were."""
import hashlib
import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# The sibling folder (two dots, a slash, its name), its data/reference subfolders, and the pathlib
# spellings of them.
SHARED_REF = re.compile(r"\.\./shared|\bshared/(data|reference)\b|[\"']shared[\"']\)?\s*/|/\s*[\"']shared[\"']")
BODY_ASSETS = REPO / "python" / "hoikit" / "data" / "body_model"
SHA256 = {  # the same hashes as python/hoikit/data/body_model/README.md
    "makehuman_base.obj": "8e761e6624b8f54536409135d1636da63b32486a90d4897f84e121d144f6fb4c",
    "rig.default.json": "8b949de35c2dd70dbb5094e57a8586c3b9a9f650775a293212581a8f67be6797",
    "weights.default.json": "c3df45e2f2165663b483b7fa3dfed6f1bd5e2dd48d8825308de1a8453a88b111",
    "LICENSE-CC0.md": "f6089cba01cb570a24712b41ab8a586ccd3cc5ef53dc266ca50b95c288956d2c",
}
MAX_DATA_BYTES = 5_000_000


def tracked_files():
    out = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True).stdout
    return [REPO / name for name in out.decode().split("\0") if name]


def text_of(path: Path):
    data = path.read_bytes()
    return None if b"\0" in data[:8192] else data.decode("utf-8", errors="replace")


def test_the_shared_pattern_catches_every_spelling():
    up, name = "..", "shared"  # spelled apart, so this file does not itself name the folder
    for line in [f'REPO.parent / "{name}" / "data"', f'join("{up}/{up}/{up}/{name}/data")', f"see {name}/reference/x.md",
                 f"cp {up}/{name}/data/c3d/a.c3d", f"Path('{name}') / 'data'"]:
        assert SHARED_REF.search(line), line
    for line in ["a shared child", "shared_refs", "Arc<Shared>", "tests/data/c3d"]:
        assert not SHARED_REF.search(line), line


def test_no_tracked_file_refers_to_shared():
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    me = Path(__file__).resolve()
    hits = []
    for path in tracked_files():
        if path == me or not path.is_file():
            continue
        text = text_of(path)
        if text is None:
            continue
        for number, line in enumerate(text.splitlines(), 1):
            if SHARED_REF.search(line):
                hits.append(f"{path.relative_to(REPO)}:{number}: {line.strip()[:120]}")
    assert not hits, "files refer to the sibling shared folder, which a clone does not have:\n" + "\n".join(hits)


def test_open_body_assets_are_the_original_bytes():
    for name, digest in SHA256.items():
        assert hashlib.sha256((BODY_ASSETS / name).read_bytes()).hexdigest() == digest, name


def test_test_data_is_documented_and_small():
    data = REPO / "tests" / "data"
    readme = (data / "README.md").read_text()
    files = [p for p in data.rglob("*") if p.is_file() and p.name != "README.md"]
    assert files
    for path in files:
        assert path.stat().st_size <= MAX_DATA_BYTES, path
        assert f"`{path.name}`" in readme or path.name in readme, f"{path.name} has no entry in tests/data/README.md"
