"""The options several commands share are declared once (commands/options.py): the same
spelling, default, choices and check in siwnet-infer, siwnet-stream, siwnet fleet, siwnet
eval and siwnet profile."""

from __future__ import annotations

import argparse

import pytest

from siwnet.commands import evaluate, fleet, infer, profile, stream
from siwnet.runtime.estimator import DECODE_CHOICES
from siwnet.runtime.frames import DEFAULT_MAX_PIXELS

PARSERS = {
    "siwnet-infer": infer.build_parser(),
    "siwnet-stream": stream.build_parser(),
    "siwnet fleet": fleet.build_parser(),
    "siwnet eval": evaluate.build_parser("siwnet eval"),
    "siwnet profile": profile.build_parser("siwnet profile"),
}
# option -> the commands that take it
SHARED = {
    "--provider": ("siwnet-infer", "siwnet-stream", "siwnet eval", "siwnet profile"),
    "--threads": ("siwnet-infer", "siwnet-stream", "siwnet eval", "siwnet profile"),
    "--decode": tuple(PARSERS),
    "--max-pixels": ("siwnet-infer", "siwnet-stream", "siwnet fleet", "siwnet eval"),
    "--calib": tuple(PARSERS),
    "--model": tuple(PARSERS),
    "--output": ("siwnet-infer", "siwnet-stream", "siwnet fleet"),
}


def action(parser: argparse.ArgumentParser, flag: str) -> argparse.Action:
    return next(a for a in parser._actions if flag in a.option_strings)


@pytest.mark.parametrize("flag", ["--provider", "--threads", "--decode", "--max-pixels"])
def test_a_shared_option_has_one_default_type_and_choice_set(flag):
    declared = {
        (
            action(PARSERS[name], flag).default,
            action(PARSERS[name], flag).type,
            tuple(action(PARSERS[name], flag).choices or ()),
        )
        for name in SHARED[flag]
    }
    assert len(declared) == 1, declared


def test_the_shared_values_come_from_the_runtime():
    assert action(PARSERS["siwnet profile"], "--decode").choices == DECODE_CHOICES
    assert {action(PARSERS[name], "--max-pixels").default for name in SHARED["--max-pixels"]} == {DEFAULT_MAX_PIXELS}
    assert all(action(PARSERS[name], "--threads").default is None for name in SHARED["--threads"])
    assert all("-o" in action(PARSERS[name], "--output").option_strings for name in SHARED["--output"])


def test_the_streams_older_output_spelling_still_works_and_is_hidden(tmp_path):
    parser = PARSERS["siwnet-stream"]
    assert parser.parse_args(["cam", "--out", str(tmp_path / "r.jsonl")]).output == tmp_path / "r.jsonl"
    assert parser.parse_args(["cam", "-o", str(tmp_path / "r.jsonl")]).output == tmp_path / "r.jsonl"
    assert "--out " not in parser.format_help() and "--output" in parser.format_help()


@pytest.mark.parametrize(
    "main,argv",
    [
        (infer.main, ["{frame}", "--max-pixels", "0"]),
        (infer.main, ["{frame}", "--threads", "0"]),
        (stream.main, ["{frame}", "--max-pixels", "0"]),
        (fleet.main, ["{frame}", "-o", "{out}", "--max-pixels", "0"]),
        (lambda argv: evaluate.main(argv), ["--model", "m.onnx", "--data", "d.csv", "--threads", "0"]),
    ],
)
def test_a_count_below_one_is_one_line_and_exit_2(main, argv, tmp_path, capsys):
    frame = tmp_path / "frame.jpg"
    frame.write_bytes(b"")
    argv = [a.format(frame=frame, out=tmp_path / "out.csv") for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    flag = argv[argv.index("0") - 1]
    assert len(err.splitlines()) == 1 and f"{flag} must be at least 1, not 0" in err
    assert not (tmp_path / "out.csv").exists()
