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
    assert infer.main(inputs + ["-o", str(tmp_path / "fused.csv"), "-q", "--smooth", "10", "--times", str(times_csv)]) == 0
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


@pytest.mark.parametrize("extra,message", [
    (["--smooth", "5", "--resume", "-o", "OUT"], "--smooth cannot --resume"),
    (["--smooth", "0"], "expected a positive number of seconds"),
    (["--times", "TIMES"], "--times goes with --smooth"),
    (["--smooth", "5", "--times", "TIMES"], "needs a header row naming `image` and `timestamp`"),
])
def test_bad_smoothing_options_are_one_line_and_exit_2(repo_root, tmp_path, capsys, extra, message):
    (tmp_path / "times.csv").write_text("image,grip\nframes/000000.jpg,0.5\n")
    extra = [str(tmp_path / "times.csv") if a == "TIMES" else str(tmp_path / "out.csv") if a == "OUT" else a
             for a in extra]
    assert infer.main([str(repo_root / "examples" / "frames")] + extra) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
