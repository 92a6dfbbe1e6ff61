"""Peak memory of one job, each in a fresh interpreter: a build of the sample subject
(its five 3-megapixel photos, a 2048² texture) and a sticker pack of two clips for
every platform, from that build's face.glb.

Each child reports its own peak resident size, ``VmHWM`` of ``/proc/self/status`` (what
``/usr/bin/time -v`` calls "Maximum resident set size"; ``getrusage`` would not do in a
child of this large process, whose size it inherits through ``fork``). Two worker
threads in the build (the renderer's pool, the outlines' threads), so the figure does
not grow with the machine; the pack with one encoder thread and with two. ``make
test-slow``: about 50 s.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from facesdk.sample import photographed_subject

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="needs Linux's /proc"),
]

#: The limits, in MB: a build was 1,440 before the work on memory (about 420 since),
#: the pack of two clips with two encoder threads 560 (about 320 since; of all six
#: about 330, from 620), with one thread (a worker of the default pool on a 2-core
#: machine) about 260 (six clips: 270).
BUILD_MB = 600
PACK_MB = {1: 300, 2: 400}

_CHILD = """
import sys
{body}
peak = [line for line in open("/proc/self/status") if line.startswith("VmHWM:")][0]
sys.stdout.write("PEAK_KB %d\\n" % int(peak.split()[1]))
"""

_BUILD = """
from facesdk.cli import main
code = main(["build", {marks!r}, "-o", {out!r}])
assert code in (0, None), code
"""

_PACK = """
from facesdk.messaging import package
files = package({glb!r}, ["joy", "sadness"], "whatsapp,telegram,imessage,signal,discord,gif,glb",
                threads={threads})
files.write({out!r})
assert "cv2" not in sys.modules, "packing loaded OpenCV"
"""


def _peak_mb(body: str) -> float:
    env = {**os.environ, "RAYON_NUM_THREADS": "2"}
    out = subprocess.run(
        [sys.executable, "-c", _CHILD.format(body=body)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        env=env,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    line = next(x for x in out.stdout.splitlines() if x.startswith("PEAK_KB "))
    return int(line.split()[1]) / 1024.0


@pytest.fixture(scope="module")
def sample(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The demo's sample subject: its photos as JPEG and its marks.json."""
    folder = tmp_path_factory.mktemp("sample")
    photographed_subject(7).write_photos(folder)
    return folder


@pytest.fixture(scope="module")
def built(sample: Path) -> tuple[Path, float]:
    out = sample / "out"
    peak = _peak_mb(_BUILD.format(marks=str(sample / "marks.json"), out=str(out)))
    return out, peak


def test_a_build_stays_under_its_memory_limit(built: tuple[Path, float]) -> None:
    out, peak = built
    assert (out / "face.glb").is_file() and (out / "texture.png").is_file()
    print(f"\nbuild: peak {peak:.0f} MB")
    assert peak < BUILD_MB


@pytest.mark.parametrize("threads", [1, 2])
def test_a_pack_stays_under_its_memory_limit(built: tuple[Path, float], threads: int) -> None:
    """Without OpenCV, which a pack has no use for (40 MB of a worker)."""
    out, _ = built
    pack = out.parent / f"pack{threads}"
    peak = _peak_mb(_PACK.format(glb=str(out / "face.glb"), out=str(pack), threads=threads))
    manifest = json.loads((pack / "manifest.json").read_text())
    assert manifest["clips"] and (pack / "gif").is_dir()
    print(f"\npack, encoder threads {threads}: peak {peak:.0f} MB")
    assert peak < PACK_MB[threads]
