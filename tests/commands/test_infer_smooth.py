"""siwnet-infer --smooth: frames fused in time order with the bundled model, resets across gaps."""

from __future__ import annotations

import csv

import pytest

from siwnet.commands import infer
from siwnet.runtime.estimate import Estimate
from siwnet.runtime.fusion import DriveFilter


def rows(path):
    with open(path, newline="") as stream:
        return list(csv.DictReader(stream))


def estimate(row):
    return Estimate(*(float(row[k]) for k in ("friction", "sigma", "lower", "upper", "grip")))


def test_smoothing_fuses_frames_in_time_order_and_restarts_after_a_gap(repo_root, tmp_path, capsys):
    frames = sorted((repo_root / "examples" / "frames").glob("*.jpg"))[:5]
    # Reverse name order, 2 s apart, then a 60 s gap before the last frame.
    times = {path: 1000.0 + 2 * i for i, path in enumerate(reversed(frames[1:]))}
    times[frames[0]] = max(times.values()) + 60.0
    times_csv = tmp_path / "times.csv"
    times_csv.write_text("image,timestamp\n" + "".join(f"{p},{t}\n" for p, t in times.items()))
    inputs = [str(p) for p in frames]
    assert infer.main(inputs + ["-o", str(tmp_path / "plain.csv"), "-q"]) == 0
    assert (
        infer.main(inputs + ["-o", str(tmp_path / "fused.csv"), "-q", "--smooth", "10", "--times", str(times_csv)]) == 0
    )
    plain = {row["image"]: row for row in rows(tmp_path / "plain.csv")}
    fused = rows(tmp_path / "fused.csv")
    order = sorted(times, key=times.get)
    assert [row["image"] for row in fused] == [str(p) for p in order]

    expected = DriveFilter(10.0, grip_from_friction=lambda f: 0.09 + 0.73 * f)
    for path, row in zip(order, fused):
        want = expected.update(estimate(plain[str(path)]), times[path])
        for key in ("friction", "sigma", "lower", "upper", "grip"):
            assert float(row[key]) == pytest.approx(getattr(want, key), abs=2e-6), (path, key)
    for path, row in zip(order[1:4], fused[1:4]):  # fused with the frames before: narrower than alone
        assert float(row["sigma"]) < float(plain[str(path)]["sigma"])
    assert fused[-1] == plain[str(order[-1])]  # after the gap: the frame alone


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--smooth", "5", "--times", "NOWHERE"], "lists none of the 8 inputs"),
        (["--smooth", "0"], "expected a positive number of seconds"),
        (["--times", "TIMES"], "--times goes with --smooth"),
        (["--smooth", "5", "--times", "TIMES"], "needs a header row naming `image` and `timestamp`"),
    ],
)
def test_bad_smoothing_options_are_one_line_and_exit_2(repo_root, tmp_path, capsys, extra, message):
    (tmp_path / "times.csv").write_text("image,grip\nframes/000000.jpg,0.5\n")
    (tmp_path / "nowhere.csv").write_text("image,timestamp\nframes/000000.jpg,1.0\nframes/000001.jpg,2.0\n")
    extra = [
        str(tmp_path / "times.csv") if a == "TIMES" else str(tmp_path / "nowhere.csv") if a == "NOWHERE" else a
        for a in extra
    ]
    assert infer.main([str(repo_root / "examples" / "frames")] + extra) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def _copy_frames(repo_root, folder, names):
    folder.mkdir()
    frames = sorted((repo_root / "examples" / "frames").glob("*.jpg"))
    for name, frame in zip(names, frames):
        (folder / name).write_bytes(frame.read_bytes())


def test_an_unreadable_input_keeps_the_others_fused_in_time_order(repo_root, tmp_path):
    folder = tmp_path / "d"
    _copy_frames(repo_root, folder, ["a.jpg", "c.jpg", "d.jpg"])
    (folder / "t.csv").write_text("image,timestamp\na.jpg,1.2\nc.jpg,1.0\nd.jpg,1.1\n")
    smooth = ["--smooth", "5", "--times", str(folder / "t.csv"), "-q"]
    assert infer.main([str(folder), "-o", str(tmp_path / "clean.csv")] + smooth) == 0
    (folder / "b.jpg").symlink_to(folder / "gone.jpg")  # broken: its time is unknown
    assert infer.main([str(folder), "-o", str(tmp_path / "broken.csv")] + smooth) == 1
    clean, broken = rows(tmp_path / "clean.csv"), rows(tmp_path / "broken.csv")
    names = [row["image"].rsplit("/", 1)[-1] for row in broken]
    assert names == ["c.jpg", "d.jpg", "a.jpg", "b.jpg"]  # time order, the file without a time last
    assert broken[:3] == clean and broken[3]["status"] == "error"


@pytest.mark.slow
def test_a_times_file_missing_some_inputs_warns_and_leaves_them_unfused(repo_root, tmp_path, capsys):
    folder = tmp_path / "d"
    _copy_frames(repo_root, folder, ["a.jpg", "b.jpg", "c.jpg"])
    (folder / "t.csv").write_text("image,timestamp\na.jpg,1.0\nc.jpg,1.5\n")
    assert infer.main([str(folder), "-o", str(tmp_path / "plain.csv"), "-q"]) == 0
    assert (
        infer.main(
            [str(folder), "-o", str(tmp_path / "fused.csv"), "-q", "--smooth", "5", "--times", str(folder / "t.csv")]
        )
        == 0
    )
    err = capsys.readouterr().err.strip()
    assert "1 of 3 inputs are not in the times file" in err and "b.jpg" in err and len(err.splitlines()) == 1
    plain = {row["image"]: row for row in rows(tmp_path / "plain.csv")}
    fused = rows(tmp_path / "fused.csv")
    assert [row["image"].rsplit("/", 1)[-1] for row in fused] == ["a.jpg", "c.jpg", "b.jpg"]
    assert fused[2] == plain[fused[2]["image"]]  # no time: the frame alone
    assert fused[1] != plain[fused[1]["image"]]  # c is fused with a


@pytest.mark.parametrize("kept", [0, 2, 5, 7])
@pytest.mark.slow
def test_resuming_a_fused_run_gives_the_rows_of_an_uninterrupted_one(repo_root, tmp_path, capsys, kept):
    frames = sorted((repo_root / "examples" / "frames").glob("*.jpg"))
    # Two drives of four frames each, 60 s apart: the fusion restarts at the fifth frame.
    times = {path: 1000.0 + 2 * i + (60 if i >= 4 else 0) for i, path in enumerate(frames)}
    times_csv = tmp_path / "times.csv"
    times_csv.write_text("image,timestamp\n" + "".join(f"{p},{t}\n" for p, t in times.items()))
    smooth = [str(p) for p in frames] + ["-q", "--smooth", "10", "--times", str(times_csv)]
    whole, cut = tmp_path / "whole.csv", tmp_path / "cut.csv"
    assert infer.main(smooth + ["-o", str(whole)]) == 0
    lines = whole.read_text().splitlines(keepends=True)
    cut.write_text("".join(lines[: 1 + kept]) + lines[1 + kept][:10])  # killed during a write
    assert infer.main(smooth + ["-o", str(cut), "--resume"]) == 0
    assert cut.read_text() == whole.read_text()


@pytest.mark.parametrize("written,resumed", [("fused", "plain"), ("plain", "fused")])
def test_resume_refuses_to_mix_fused_and_unfused_rows(repo_root, tmp_path, capsys, written, resumed):
    frames = sorted((repo_root / "examples" / "frames").glob("*.jpg"))
    times_csv = tmp_path / "times.csv"
    times_csv.write_text("image,timestamp\n" + "".join(f"{p},{1000 + 2 * i}\n" for i, p in enumerate(frames)))
    smooth = ["--smooth", "10", "--times", str(times_csv)]
    plain = [str(p) for p in frames] + ["-q"]
    out = tmp_path / "cut.csv"
    assert infer.main(plain + ["-o", str(out)] + (smooth if written == "fused" else [])) == 0
    lines = out.read_text().splitlines(keepends=True)
    out.write_text("".join(lines[:6]))  # stopped after five rows
    before = out.read_bytes()
    capsys.readouterr()
    assert infer.main(plain + ["-o", str(out), "--resume"] + (smooth if resumed == "fused" else [])) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "it is left as it was" in err
    assert (
        "resume it with the --smooth and --times it was written with"
        if resumed == "plain"
        else "resume it without --smooth"
    ) in err
    assert out.read_bytes() == before
