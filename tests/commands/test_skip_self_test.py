"""--skip-self-test leaves a trace: one line on stderr, and a mark in every output of the run
(docs/inference.md), through the commands as a user runs them. Before, none of them said anything."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pandas
import pytest

from siwnet.models import DEFAULT_INT8_MODEL

BIN = Path(sys.executable).parent
NOTE = "--skip-self-test: the model's graph hash and known answers were not checked"


def run(*command, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run([*map(str, command)], capture_output=True, text=True, timeout=timeout, check=False)


@pytest.fixture(scope="module")
def frames(repo_root) -> Path:
    return repo_root / "examples" / "frames"


@pytest.mark.slow
def test_siwnet_infer_marks_csv_jsonl_and_mcap_and_resume_keeps_to_the_mode(frames, tmp_path):
    infer = [BIN / "siwnet-infer", frames, "--int8", "--no-progress"]
    out = tmp_path / "rows.csv"
    done = run(*infer, "-o", out, "--skip-self-test")
    assert done.returncode == 0, done.stderr
    assert done.stderr.count(NOTE) == 1 and done.stderr.startswith("siwnet-infer: --skip-self-test")
    lines = out.read_text().splitlines()
    assert lines[0] == "image,status,friction,sigma,lower,upper,grip,error,self_test"
    assert len(lines) == 9 and all(line.endswith(",skipped") for line in lines[1:])
    table = pandas.read_csv(out)  # a reader of the contract's columns reads the file as before
    assert list(table.columns[:8]) == ["image", "status", "friction", "sigma", "lower", "upper", "grip", "error"]
    assert set(table["self_test"]) == {"skipped"} and set(table["status"]) == {"ok"}

    checked = tmp_path / "checked.csv"
    done = run(*infer, "-o", checked)
    assert done.returncode == 0 and NOTE not in done.stderr
    assert checked.read_text().splitlines()[0] == "image,status,friction,sigma,lower,upper,grip,error"
    assert [row["friction"] for row in csv.DictReader(checked.open())] == list(
        pandas.read_csv(out, dtype=str)["friction"]
    )

    # --resume keeps to the mode the file was written in, and refuses the other in one line.
    before = out.read_bytes()
    done = run(*infer, "-o", out, "--resume")
    assert done.returncode == 2 and "skipped its self-test" in done.stderr and done.stderr.count("\n") == 1
    assert out.read_bytes() == before
    done = run(*infer, "-o", checked, "--resume", "--skip-self-test")
    assert done.returncode == 2 and "passed its self-test" in done.stderr
    done = run(*infer, "-o", out, "--resume", "--skip-self-test")
    assert done.returncode == 0 and out.read_bytes() == before, done.stderr

    jsonl = tmp_path / "rows.jsonl"
    assert run(*infer, "-o", jsonl, "--skip-self-test").returncode == 0
    assert all(json.loads(line)["self_test"] == "skipped" for line in jsonl.read_text().splitlines())

    pytest.importorskip("mcap")
    from mcap.reader import make_reader

    for name, extra in (("skipped.mcap", ["--skip-self-test"]), ("checked.mcap", [])):
        assert run(*infer, "-o", tmp_path / name, *extra).returncode == 0
        with open(tmp_path / name, "rb") as file:
            metadata = {record.name: record.metadata for record in make_reader(file).iter_metadata()}
        assert metadata == ({"siwnet": {"self_test": "skipped"}} if extra else {})


def test_siwnet_stream_marks_every_record(frames, tmp_path):
    import cv2

    video = tmp_path / "drive.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (1920, 1024))
    for path in sorted(frames.glob("*.jpg")):
        writer.write(cv2.imread(str(path)))
    writer.release()
    out = tmp_path / "records.jsonl"
    done = run(BIN / "siwnet-stream", video, "--int8", "--every-frame", "-o", out, "--skip-self-test")
    assert done.returncode == 0, done.stderr
    assert done.stderr.count(NOTE) == 1
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(records) == 8 and all(record["self_test"] == "skipped" for record in records)
    checked = tmp_path / "checked.jsonl"
    assert run(BIN / "siwnet-stream", video, "--int8", "--every-frame", "-o", checked, "-q").returncode == 0
    assert all("self_test" not in json.loads(line) for line in checked.read_text().splitlines())
    # CSV records: a self_test column in the skipped run only, and a file of the other kind refused.
    rows = tmp_path / "records.csv"
    assert run(BIN / "siwnet-stream", video, "--int8", "--every-frame", "-o", rows, "--skip-self-test").returncode == 0
    table = list(csv.DictReader(rows.open()))
    assert len(table) == 8 and all(row["self_test"] == "skipped" for row in table)
    before = rows.read_bytes()
    done = run(BIN / "siwnet-stream", video, "--int8", "--every-frame", "-o", rows, "-q")
    assert done.returncode == 2 and "skipped its self-test" in done.stderr and rows.read_bytes() == before


@pytest.mark.slow
def test_eval_and_profile_say_it_in_their_json(frames, repo_root, tmp_path):
    labels = tmp_path / "labels.csv"
    labels.write_text(
        "image,grip\n"
        + "".join(f"{path},{0.2 + 0.07 * i:.2f}\n" for i, path in enumerate(sorted(frames.glob("*.jpg"))))
    )
    camera = ["--calib", repo_root / "examples" / "camera.yaml"]
    evaluate = [BIN / "siwnet", "eval", "--model", DEFAULT_INT8_MODEL, "--data", labels, *camera, "--json"]
    predictions = tmp_path / "predictions.csv"
    done = run(*evaluate, "--skip-self-test", "--predictions", predictions)
    assert done.returncode == 0, done.stderr
    assert done.stderr.count(NOTE) == 1 and json.loads(done.stdout)["self_test"] == "skipped"
    assert set(pandas.read_csv(predictions)["self_test"]) == {"skipped"}
    assert json.loads(run(*evaluate).stdout)["self_test"] == "passed"
    table = run(*evaluate[:-1], "--skip-self-test").stdout
    assert table.splitlines()[0].endswith("; model self-test skipped")

    done = run(
        BIN / "siwnet",
        "profile",
        "--model",
        DEFAULT_INT8_MODEL,
        "--images",
        frames,
        "--runs",
        "2",
        "--warmup",
        "0",
        "--cores",
        "1",
        "--json",
        "-",
        "--skip-self-test",
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr.count(NOTE) == 1 and json.loads(done.stdout)["self_test"] == "skipped"
    assert "model self-test skipped" in done.stderr  # the table, on stderr with --json -


@pytest.mark.slow
def test_fleet_marks_its_rows_and_its_summary(frames, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "fleet.csv"
    done = run(
        BIN / "siwnet",
        "fleet",
        frames,
        "--model",
        DEFAULT_INT8_MODEL,
        "-o",
        out,
        "--workers",
        "1",
        "--skip-self-test",
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr.count(NOTE) == 1 and "model self-test skipped" in done.stderr
    assert set(pandas.read_csv(out)["self_test"]) == {"skipped"}
    assert NOTE in Path(f"{out}.ray.log").read_text()  # the Ray log beside the output tells it too
    parquet = tmp_path / "fleet.parquet"
    done = run(
        BIN / "siwnet",
        "fleet",
        frames,
        "--model",
        DEFAULT_INT8_MODEL,
        "-o",
        parquet,
        "--workers",
        "1",
        "--skip-self-test",
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    import pyarrow.parquet as pq

    assert pq.read_schema(parquet).metadata[b"siwnet.self_test"] == b"skipped"
    assert len(pq.read_table(parquet)) == 8
