"""The command line's contract, pinned by property-based tests: whatever the arguments,
every command exits 0, or 2 with one line on stderr naming what is wrong, never a
traceback and never 1 (which means a bug).

Hypothesis draws argument lists for each command from malformed and well-formed
pieces: numbers out of range, not numbers, NaN and infinities, paths that do not exist,
folders where files belong, files that hold something else (JSON that is not marks,
bytes that are not a GLB or a photo), unknown views, expressions and options. The
commands that would run a whole job (build, demo) are given inputs that fail before
it starts, or none, so each example stays fast.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from facesdk.cli import main

from .helpers import hypothesis_examples

EXAMPLES = settings(
    **hypothesis_examples(60),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("cli-contract")
    (root / "folder").mkdir()
    (root / "garbage.bin").write_bytes(b"\x00\xff" * 40)
    (root / "not_marks.json").write_text(json.dumps({"version": 1, "images": "none"}))
    (root / "broken.json").write_text("{ not json")
    (root / "cut.jpg").write_bytes(b"\xff\xd8\xff\xe0" + b"\x00" * 30 + b"\xff\xd9")
    (root / "fake.glb").write_bytes(b"glTF\x02\x00\x00\x00\x14\x00\x00\x00" + b"\x00" * 8)
    (root / "expressions.json").write_text(
        json.dumps({"version": 1, "shapes": {"x": {"movers": [{"move": [0, 0, "a"]}]}}})
    )
    return {
        "missing": str(root / "missing" / "file.json"),
        "folder": str(root / "folder"),
        "garbage": str(root / "garbage.bin"),
        "not_marks": str(root / "not_marks.json"),
        "broken": str(root / "broken.json"),
        "cut_jpeg": str(root / "cut.jpg"),
        "fake_glb": str(root / "fake.glb"),
        "bad_expressions": str(root / "expressions.json"),
        "out_file": str(root / "out" / "result.json"),
        "out_under_file": str(root / "garbage.bin" / "x.png"),
    }


NUMBERS = st.one_of(
    st.integers(-(10**6), 10**6).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(str),
    st.sampled_from(["", "abc", "1e999", "-0", "0x10", "63mm", "nan", "inf", " 5 "]),
)
SIZES = st.one_of(
    st.tuples(st.integers(-5, 20000), st.integers(-5, 20000)).map(lambda s: f"{s[0]}x{s[1]}"),
    st.sampled_from(["", "x", "512", "0x0", "axb", "512x", "1x1x1"]),
)
WORDS = st.one_of(
    st.text(
        alphabet=st.characters(blacklist_categories=["Cs"], blacklist_characters="\x00"),
        max_size=12,
    ),
    st.sampled_from(["front", "left", "joy", "blink", "phone", "default", "high", "png"]),
)


def _path(files: dict[str, str], *keys: str) -> st.SearchStrategy[str]:
    return st.sampled_from([files[k] for k in keys])


def _run(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    out = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's own exits
            code = exc.code if isinstance(exc.code, int) else 2
    return int(code or 0), err.getvalue()


def _check(argv: list[str]) -> None:
    code, err = _run(argv)
    assert "Traceback" not in err, (argv, err)
    assert code in (0, 2), (argv, code, err)
    if code == 2:
        lines = [line for line in err.splitlines() if line.strip()]
        assert len(lines) == 1, (argv, err)
        assert lines[0].startswith("facesdk"), (argv, err)


@EXAMPLES
@given(data=st.data())
def test_reconstruct(files: dict[str, str], data: Any) -> None:
    argv = [
        "reconstruct",
        data.draw(_path(files, "missing", "folder", "garbage", "not_marks", "broken", "cut_jpeg")),
    ]
    if data.draw(st.booleans()):
        argv += ["--ipd-mm", data.draw(NUMBERS)]
    if data.draw(st.booleans()):
        argv += ["-o", data.draw(_path(files, "folder", "out_under_file", "out_file"))]
    if data.draw(st.booleans()):
        argv += ["--overlay", data.draw(_path(files, "garbage", "out_under_file"))]
    _check(argv)


@EXAMPLES
@given(data=st.data())
def test_marks(files: dict[str, str], data: Any) -> None:
    kind = data.draw(st.sampled_from(["check", "import labelme", "import csv"]))
    argv = ["marks", *kind.split()]
    argv.append(data.draw(_path(files, "missing", "folder", "garbage", "not_marks", "broken")))
    if kind == "import csv" and data.draw(st.booleans()):
        argv += ["--photo", data.draw(WORDS)]
    if kind.startswith("import"):
        argv += ["-o", data.draw(_path(files, "folder", "out_under_file", "out_file"))]
    _check(argv)


@EXAMPLES
@given(data=st.data())
def test_build(files: dict[str, str], data: Any) -> None:
    argv = [
        "build",
        data.draw(_path(files, "missing", "folder", "garbage", "not_marks", "broken")),
        "-o",
        data.draw(_path(files, "out_under_file", "folder", "out_file")),
    ]
    for option, values in (
        ("--ipd-mm", NUMBERS),
        ("--texture-size", NUMBERS),
        ("--glb-texture-size", NUMBERS),
        ("--detail", WORDS),
        ("--expressions", _path(files, "missing", "bad_expressions", "garbage", "folder")),
    ):
        if data.draw(st.booleans()):
            argv += [option, data.draw(values)]
    _check(argv)


@EXAMPLES
@given(data=st.data())
def test_render(files: dict[str, str], data: Any) -> None:
    argv = ["render", data.draw(_path(files, "missing", "folder", "garbage", "fake_glb"))]
    if data.draw(st.booleans()):
        argv += ["--view", data.draw(WORDS)]
    if data.draw(st.booleans()):
        argv += ["--size", data.draw(SIZES)]
    if data.draw(st.booleans()):
        argv += [
            "-o",
            data.draw(
                st.one_of(
                    _path(files, "folder", "out_under_file"),
                    st.sampled_from(["x.gif", "y.jpeg", "z"]),
                )
            ),
        ]
    _check(argv)


@EXAMPLES
@given(data=st.data())
def test_clip_and_expressions(files: dict[str, str], data: Any) -> None:
    if data.draw(st.booleans()):
        argv = ["clip", data.draw(_path(files, "missing", "folder", "garbage", "fake_glb"))]
        if data.draw(st.booleans()):
            argv += ["--expression", data.draw(WORDS)]
        for option, values in (
            ("--texture-size", NUMBERS),
            ("--texture-format", WORDS),
            ("-o", _path(files, "folder", "out_under_file")),
        ):
            if data.draw(st.booleans()):
                argv += [option, data.draw(values)]
    else:
        argv = [
            "expressions",
            "--expressions",
            data.draw(_path(files, "missing", "bad_expressions", "garbage", "broken", "folder")),
        ]
    _check(argv)


@EXAMPLES
@given(data=st.data())
def test_head_and_demo(files: dict[str, str], data: Any) -> None:
    if data.draw(st.booleans()):
        argv = ["head", "export", data.draw(_path(files, "folder", "out_under_file"))]
    else:
        # Only refusals: a bad number, or an output where a file is.
        argv = ["demo", "-o", files["out_under_file"]]
        if data.draw(st.booleans()):
            argv += ["--seed", data.draw(NUMBERS)]
        if data.draw(st.booleans()):
            argv += ["--texture-size", data.draw(NUMBERS)]
    _check(argv)


@EXAMPLES
@given(data=st.data())
def test_mark_and_view(files: dict[str, str], data: Any) -> None:
    # Only refusals: a server that started would serve until interrupted.
    if data.draw(st.booleans()):
        argv = ["mark", data.draw(_path(files, "missing", "folder", "garbage", "cut_jpeg"))]
        if data.draw(st.booleans()):
            argv += ["-o", data.draw(_path(files, "garbage", "out_under_file"))]
    else:
        argv = ["view", data.draw(_path(files, "missing", "folder", "garbage", "fake_glb"))]
    if data.draw(st.booleans()):
        argv += ["--port", data.draw(NUMBERS)]
    _check(argv)


@EXAMPLES
@given(data=st.data())
def test_batch(files: dict[str, str], data: Any) -> None:
    jobs = data.draw(_path(files, "missing", "folder", "garbage", "broken", "not_marks"))
    out = data.draw(_path(files, "folder", "out_under_file", "garbage"))
    argv = ["batch", jobs, "-o", out, "--engine", data.draw(st.sampled_from(["serial", "local"]))]
    for option, values in (("--workers", NUMBERS), ("--retries", NUMBERS), ("--engine", WORDS)):
        if data.draw(st.booleans()):
            argv += [option, data.draw(values)]
    _check(argv)


@EXAMPLES
@given(argv=st.lists(WORDS, max_size=4))
def test_any_words(argv: list[str]) -> None:
    # Commands that would run a job on their own (demo; head export writing a file
    # named by a word; mark and view serving a folder or file a word names) are given
    # an option they refuse first.
    if argv[:1] in (["demo"], ["head"], ["mark"], ["view"]):
        argv = [*argv, "--no-such-option"]
    _check(argv)


def test_a_successful_command_exits_0(files: dict[str, str]) -> None:
    code, err = _run(["expressions"])
    assert code == 0 and not err
    assert Path(files["folder"]).is_dir()
