"""Copy the parts of three.js the viewer page uses from node_modules into the package.

``python tools/vendor_three.py`` (``make install`` runs it after ``npm ci``) writes
``python/facesdk/web/static/vendor/three/``:

- ``three.module.js`` and ``three.core.js`` (three's ``build/``);
- the addons the viewer imports, under ``addons/`` with the layout of three's
  ``examples/jsm/`` (``addons/controls/OrbitControls.js``, ...), with every module they
  import relatively, followed recursively;
- three's ``LICENSE``.

The addons import ``'three'``, a bare specifier that only an import map resolves, and
the page's Content-Security-Policy blocks inline import maps. So each addon's
``from 'three'`` is rewritten to the relative path of ``three.module.js``; any other
bare specifier is an error. The folder is rebuilt from scratch each run (it is not
committed; see .gitignore). Python's standard library only.
"""

from __future__ import annotations

import argparse
import json
import posixpath
import re
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "node_modules" / "three"
DEST = ROOT / "python" / "facesdk" / "web" / "static" / "vendor" / "three"
VERSION = "0.187.0"

#: three's build files, copied as they are (three.module.js imports ./three.core.js).
BUILD = ("build/three.module.js", "build/three.core.js")
#: The addons the viewer imports (relative to examples/jsm/); their imports follow.
ADDONS = (
    "controls/OrbitControls.js",
    "loaders/GLTFLoader.js",
    "utils/BufferGeometryUtils.js",
    "libs/meshopt_decoder.module.js",
)

# A top-level `import ... from 'x'`, `export ... from 'x'` or `import 'x'` (at the start of
# a line: the doc comments quote `import ... from 'three/addons/...'` indented, after `*`).
_STATEMENT = re.compile(
    r"""^(?P<head>(?:import|export)\b[^;'"]*?(?:\bfrom\s*)?)(?P<q>['"])(?P<spec>[^'"\n]+)(?P=q)""",
    re.MULTILINE,
)


def _rewrite(text: str, rel: str) -> tuple[str, list[str]]:
    """An addon's text with ``'three'`` made relative, and the modules it imports
    relatively (paths under examples/jsm/, like ``rel``, its own)."""
    deps: list[str] = []
    here = posixpath.dirname(rel)
    three = posixpath.relpath("three.module.js", posixpath.join("addons", here))

    def sub(m: re.Match[str]) -> str:
        spec = m["spec"]
        if spec == "three":
            return f"{m['head']}{m['q']}{three}{m['q']}"
        if spec.startswith(("./", "../")):
            deps.append(posixpath.normpath(posixpath.join(here, spec)))
            return m.group(0)
        raise SystemExit(f"vendor_three: {rel} imports {spec!r}, which cannot be vendored")

    out = _STATEMENT.sub(sub, text)
    if re.search(r"""\bimport\s*\(\s*['"]""", out):
        raise SystemExit(f"vendor_three: {rel} has a dynamic import, which is not followed")
    return out, deps


def vendor(source: Path = SOURCE, dest: Path = DEST) -> list[Path]:
    """Rebuild ``dest`` from the three package at ``source``; returns the files written."""
    package = source / "package.json"
    if not package.is_file():
        raise SystemExit(f"vendor_three: no three.js at {source} (run `npm ci` first)")
    version = json.loads(package.read_text(encoding="utf-8")).get("version")
    if version != VERSION:
        print(
            f"vendor_three: warning: node_modules has three {version}, the viewer was "
            f"written for {VERSION}",
            file=sys.stderr,
        )
    tmp = dest.with_name(dest.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    written: list[Path] = []

    def write(rel: str, data: bytes) -> None:
        out = tmp / rel
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(data)
        written.append(dest / rel)

    for rel in BUILD:
        write(posixpath.basename(rel), (source / rel).read_bytes())
    todo, done = list(ADDONS), set()
    while todo:
        rel = todo.pop()
        if rel in done:
            continue
        done.add(rel)
        path = source / "examples" / "jsm" / rel
        if not path.is_file():
            raise SystemExit(f"vendor_three: {path} is missing")
        text, deps = _rewrite(path.read_bytes().decode("utf-8"), rel)
        write(f"addons/{rel}", text.encode("utf-8"))
        todo.extend(deps)
    write("LICENSE", (source / "LICENSE").read_bytes())
    shutil.rmtree(dest, ignore_errors=True)
    tmp.rename(dest)
    return sorted(written)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--source", type=Path, default=SOURCE, help="the three npm package")
    parser.add_argument("--dest", type=Path, default=DEST, help="the folder to (re)write")
    args = parser.parse_args(argv)
    files = vendor(args.source, args.dest)
    size = sum(f.stat().st_size for f in files)
    print(f"vendor_three: {len(files)} files, {size / 1e6:.1f} MB in {args.dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
