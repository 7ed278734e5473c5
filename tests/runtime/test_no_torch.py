"""The runtime runs end to end with torch and onnx unimportable, as on a board."""

from __future__ import annotations


def test_siwnet_infer_and_profile_run_without_torch_or_onnx(
    tmp_path, onnx_model_path, small_camera_path, run_without_torch, write_frames
):
    write_frames(tmp_path, 3)
    out = tmp_path / "results.csv"
    result = run_without_torch(f"""
        from siwnet.commands import infer
        from siwnet.commands.main import main
        code = infer.main([{str(tmp_path)!r}, '--model', {str(onnx_model_path)!r},
                           '--calib', {str(small_camera_path)!r}, '-o', {str(out)!r}, '-q'])
        assert code == 0, code
        code = main(['profile', '--model', {str(onnx_model_path)!r}, '--calib', {str(small_camera_path)!r},
                     '--images', {str(tmp_path)!r}, '--runs', '3', '--warmup', '1', '--cores', '1', '--threads', '1'])
        assert code == 0, code
        blocked = sorted(n for n in sys.modules if n.split('.')[0] in ('torch', 'onnx'))
        assert not blocked, blocked
        print('ran without torch')
    """)
    assert result.returncode == 0, result.stderr
    assert "ran without torch" in result.stdout
    rows = out.read_text().splitlines()
    assert len(rows) == 4 and all(",ok," in row for row in rows[1:])
