"""``aloha-gpa train --data`` on a LeRobotDataset v3.0 folder: the same recording and batches as
from the HDF5 folder it was exported from (frames up to video compression)."""

import json
import shutil

import numpy as np
import pytest

from aloha_gpa.cli import main
from aloha_gpa.data import read_recording
from aloha_gpa.data.lerobot.export import export_lerobot
from aloha_gpa.training.config import make_train_config
from aloha_gpa.training.families import CHUNK

IMAGE_TOLERANCE = 12.0
"""Mean absolute pixel difference (of 255) allowed between the two sets' images: H.264 at CRF 30
on the fixture's tiny 24x32 frames (the export test measured 5.6 for top, 9.3 for left_wrist)."""
CAMERAS = ("top", "left_wrist")


@pytest.fixture(scope="module")
def exported(recorded, tmp_path_factory):
    """The `recorded` HDF5 folder and its LeRobotDataset export."""
    folder, _ = recorded
    out = tmp_path_factory.mktemp("lerobot_training") / "dataset"
    export_lerobot(folder, out, show_progress=False)
    return folder, out


def _datasets(data, out):
    config = make_train_config("act", data, out, preset="smoke", cameras=CAMERAS, val_fraction=0.5)
    return CHUNK.datasets(config, CHUNK.read_recording(config))


def test_same_recording(exported):
    folder, out = exported
    hdf5, lerobot = read_recording(folder).env, read_recording(out).env
    fields = ("task", "control_hz", "cameras", "image_size")
    assert [getattr(lerobot, f) for f in fields] == [getattr(hdf5, f) for f in fields]
    assert read_recording(out).episodes == 2


def test_same_batches_and_stats(exported, tmp_path):
    folder, out = exported
    hdf5, lerobot = _datasets(folder, tmp_path / "a"), _datasets(out, tmp_path / "b")
    for name in ("train", "val"):
        x, y = getattr(hdf5, name), getattr(lerobot, name)
        assert len(x) == len(y) > 0
        errors = []
        for item in range(0, len(x), 37):
            a, b = x[item], y[item]
            for key in ("qpos", "action", "is_pad", "episode", "t"):
                assert a[key].equal(b[key]), (name, item, key)
            assert a["images"].shape == b["images"].shape
            errors.append((a["images"].float() - b["images"].float()).abs().mean().item())
        assert np.mean(errors) < IMAGE_TOLERANCE, errors
    for key in ("qpos_mean", "qpos_std", "action_mean", "action_std"):
        assert getattr(hdf5.normalizer, key).equal(getattr(lerobot.normalizer, key)), key


def test_smoke_training_run(exported, tmp_path):
    _, out = exported
    argv = ["train", "--policy", "act", "--preset", "smoke", "--steps", "2", "--data", str(out)]
    assert main([*argv, "--out", str(tmp_path / "run")]) == 0


def _broken_copy(out, tmp_path, change):
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    info = json.loads((bad / "meta" / "info.json").read_text())
    change(info)
    (bad / "meta" / "info.json").write_text(json.dumps(info))
    return bad


def test_refused_folders_give_one_line_errors(exported, tmp_path, capsys):
    _, out = exported

    def seven_d(info):
        info["features"]["observation.state"]["shape"] = [7]

    def rate(info):
        info["fps"] = 30

    for change, expected in ((seven_d, "features.observation.state"), (rate, "fps 30")):
        bad = _broken_copy(out, tmp_path / change.__name__, change)
        argv = ["train", "--policy", "act", "--preset", "smoke", "--steps", "2", "--data", str(bad)]
        assert main([*argv, "--out", str(tmp_path / "run")]) == 1
        error = capsys.readouterr().err.strip()
        assert error.startswith("aloha-gpa: error: ") and "\n" not in error and expected in error
        assert "info.json" in error


def test_unknown_task_sentence(tmp_path):
    from aloha_gpa.data.lerobot.dataset import task_of

    assert task_of("Insert the peg into the socket.", tmp_path) == "insertion"
    sentence = "Pick up the cube with the right arm and transfer it to the left arm."
    assert task_of(sentence, tmp_path) == "transfer_cube"
    with pytest.raises(ValueError, match="names no one ALOHA task"):
        task_of("Fold the towel.", tmp_path)
