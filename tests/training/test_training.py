"""Training: presets, smoke runs of every policy, checkpoints, exact resume, errors, grasp pretraining."""

import copy
import json
import shutil

import pytest
import torch

from aloha_gpa import precision
from aloha_gpa.cli import main as cli
from aloha_gpa.data import Recording, read_recording
from aloha_gpa.envs import RenderConfig
from aloha_gpa.models import POLICY_NAMES, ACTConfig, PolicyConfig
from aloha_gpa.training import (
    CheckpointError,
    TrainConfig,
    load_detector,
    load_policy,
    load_run_config,
    make_train_config,
    train,
)
from aloha_gpa.training.checkpoint import read_tensors, upgrade_metadata
from aloha_gpa.training.data import StepBatchSampler

from .conftest import ENV, SIZE, write_episodes


def smoke(policy, data, out, **overrides):
    settings = {"steps": 4, "val_every": 2, "checkpoint_every": 2, "log_every": 1, "val_batches": 1}
    return make_train_config(policy, data, out, preset="smoke", **{**settings, **overrides})


def observation(seed=0):
    generator = torch.Generator().manual_seed(seed)
    return {
        "images": torch.randint(0, 256, (1, 1, 3, *SIZE), dtype=torch.uint8, generator=generator),
        "qpos": torch.randn(1, 14, generator=generator),
    }


def test_presets_build_valid_configs(data_folder, tmp_path, monkeypatch):
    for preset, size in (("paper", (480, 640)), ("cpu", (120, 160)), ("smoke", (60, 80))):
        config = make_train_config("gpa_ram", data_folder, tmp_path / "run", preset=preset)
        assert config.input_size == size
        assert (config.model.act.state_size, config.model.act.action_size) == (14, 14)  # the data's env
        assert TrainConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
        earlier = config.to_dict()  # runs saved before input_size was named
        earlier["image_size"] = earlier.pop("input_size")
        assert TrainConfig.from_dict(json.loads(json.dumps(earlier))) == config
    for native in (True, False):  # the cpu preset's bf16: where the hardware computes it
        monkeypatch.setattr(precision, "native_bf16", lambda device=None, native=native: native)
        config = make_train_config("act", data_folder, tmp_path, preset="cpu")
        assert config.bf16 is native and config.model.inference.bf16 is native
        assert make_train_config("act", data_folder, tmp_path, preset="cpu", bf16=True).bf16 is True
    assert make_train_config("act", data_folder, tmp_path, preset="paper").model.act.d_model == 512


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"policy": "bc"}, "policy: unknown name 'bc'"),
        ({"preset": "huge"}, "preset: unknown preset 'huge'"),
        ({"steps": 0}, r"expected positive values, got \{'steps': 0\}"),
        ({"schedule": "step"}, "schedule: 'step'"),
        ({"val_fraction": 1.0}, r"val_fraction: expected a value in \(0, 1\)"),
    ],
)
def test_config_errors_name_the_field(tmp_path, overrides, message):
    model = PolicyConfig(act=ACTConfig(state_size=14, action_size=14))
    values = {"policy": "act", "data": str(tmp_path), "out": str(tmp_path), "model": model, **overrides}
    with pytest.raises(ValueError, match=message):
        TrainConfig(**values)


def test_batch_order_depends_only_on_the_step():
    full = StepBatchSampler(20, 3, seed=5)
    batches = [b for _, b in zip(range(14), full, strict=False)]
    resumed = [b for _, b in zip(range(7), StepBatchSampler(20, 3, seed=5, start_step=7), strict=False)]
    assert resumed == batches[7:]
    first_epoch = [item for batch in batches[:6] for item in batch]
    assert len(first_epoch) == len(set(first_epoch)) == 18  # no repeats within an epoch
    ranks = [next(iter(StepBatchSampler(20, 3, seed=5, rank=r, world_size=2))) for r in (0, 1)]
    assert not set(ranks[0]) & set(ranks[1])


@pytest.mark.parametrize("name", POLICY_NAMES)
def test_smoke_training_gives_a_checkpoint_that_acts_like_the_model(
    name, data_folder, detector_folder, tmp_path
):
    grasp = str(detector_folder) if name.startswith("gpa_") else None
    summary = train(smoke(name, data_folder, tmp_path / "run", grasp_checkpoint=grasp), show_progress=False)
    run = tmp_path / "run"
    assert summary.step == 4 and (run / "loss_curve.png").stat().st_size > 0
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records if "loss" in r] == [1, 2, 3, 4]
    assert [r["step"] for r in records if "val_loss" in r] == [2, 4]
    assert {p.name for p in (run / "checkpoints").iterdir()} == {
        "step_0000002",
        "step_0000004",
        "last",
        "best",
    }
    loaded, info = load_policy(run / "checkpoints" / "last")
    assert info["policy"] == name and info["env"] == ENV and info["input_size"] == SIZE
    assert info["cameras"] == ("top",) and info["step"] == 4 and info["data"] == str(data_folder)
    summary.policy.eval()
    obs = observation()
    torch.testing.assert_close(loaded.predict_action_chunk(obs), summary.policy.predict_action_chunk(obs))
    assert torch.equal(loaded.normalizer.action_std, summary.policy.normalizer.action_std)
    if name == "act":  # one compiled load: the same chunks
        compiled, _ = load_policy(run / "checkpoints" / "last", compile=True)
        assert compiled.inference.compile and not loaded.inference.compile
        torch.testing.assert_close(compiled.predict_action_chunk(obs), loaded.predict_action_chunk(obs))


def test_a_bf16_run_infers_in_bf16_only_where_bf16_is_native(data_folder, tmp_path, monkeypatch):
    """A run trained under bf16 on a machine with AMX, evaluated on one without: fp32 (emulated
    bf16 is many times slower), unless asked for."""
    train(smoke("act", data_folder, tmp_path / "run", steps=1, bf16=True), show_progress=False)
    last = tmp_path / "run" / "checkpoints" / "last"
    for native in (True, False):
        monkeypatch.setattr(precision, "native_bf16", lambda device=None, native=native: native)
        assert load_policy(last)[0].inference.bf16 is native
    assert load_policy(last, bf16=True)[0].inference.bf16 is True


def curve(run):
    """The metrics of a run without their wall-clock times."""
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in r.items() if k != "time_s"} for r in records]


def test_resume_continues_the_same_loss_curve(data_folder, tmp_path):
    run = tmp_path / "run"
    config = smoke("act", data_folder, run, steps=6, checkpoint_every=3, schedule="cosine", warmup_steps=2)
    train(config, show_progress=False)
    uninterrupted = curve(run)
    final = read_tensors(run / "checkpoints" / "last" / "model.safetensors")
    # Interrupted after the step-3 checkpoint: only that one survives as `last`.
    shutil.rmtree(run / "checkpoints" / "last")
    shutil.copytree(run / "checkpoints" / "step_0000003", run / "checkpoints" / "last")
    assert cli(["train", "--resume", str(run)]) == 0
    assert curve(run) == uninterrupted and len(uninterrupted) == 9
    resumed = read_tensors(run / "checkpoints" / "last" / "model.safetensors")
    assert all(torch.equal(resumed[key], final[key]) for key in final)
    assert load_run_config(run) == config


def test_a_resumed_bf16_run_goes_on_in_fp32_when_asked(data_folder, tmp_path, capsys, monkeypatch):
    run = tmp_path / "run"
    train(smoke("act", data_folder, run, steps=2, bf16=True), show_progress=False)
    monkeypatch.setattr(precision, "native_bf16", lambda device=None: False)
    assert cli(["train", "--resume", str(run), "--steps", "3"]) == 0  # as it was, with a note
    assert "this machine emulates" in capsys.readouterr().out and load_run_config(run).bf16
    assert cli(["train", "--resume", str(run), "--steps", "4", "--no-bf16"]) == 0
    config = load_run_config(run)
    assert not config.bf16 and not config.model.inference.bf16 and config.steps == 4


def test_gpa_without_a_detector_is_refused(data_folder, tmp_path, capsys):
    assert (
        cli(["train", "--policy", "gpa_ram", "--data", str(data_folder), "--out", str(tmp_path / "r")]) == 1
    )
    error = capsys.readouterr().err.strip()
    assert error.count("\n") == 0 and "aloha-gpa pretrain-grasp" in error


def test_detector_for_other_images_is_refused(detector_folder):
    with pytest.raises(CheckpointError, match=r"trained on cameras \['top'\] at \[60, 80\]"):
        load_detector(detector_folder, cameras=("top",), input_size=(120, 160))


def test_existing_run_needs_resume(data_folder, tmp_path):
    config = smoke("act", data_folder, tmp_path / "run", steps=2)
    train(config, show_progress=False)
    with pytest.raises(ValueError, match="already holds a training run; pass --resume"):
        train(config, show_progress=False)


def test_missing_or_corrupt_checkpoints_give_clear_errors(data_folder, tmp_path, capsys):
    with pytest.raises(CheckpointError, match="no such run or checkpoint folder"):
        load_policy(tmp_path / "nothing")
    train(smoke("act", data_folder, tmp_path / "run", steps=2), show_progress=False)
    model = tmp_path / "run" / "checkpoints" / "best" / "model.safetensors"
    model.write_bytes(model.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match=r"model.safetensors: not a readable safetensors file"):
        load_policy(tmp_path / "run")
    (model.parent / "config.json").write_text("{")
    with pytest.raises(CheckpointError, match=r"config.json: not valid JSON"):
        load_policy(model.parent)
    assert cli(["train", "--resume", str(tmp_path / "nothing")]) == 1
    assert "no run to resume" in capsys.readouterr().err


def test_pretrain_grasp_reports_validation_errors(data_folder, tmp_path, capsys):
    out = tmp_path / "grasp"
    argv = [
        "pretrain-grasp",
        "--data",
        str(data_folder),
        "--preset",
        "smoke",
        "--steps",
        "2",
        "--out",
        str(out),
        "--bf16",
    ]
    assert cli(argv) == 0
    printed = capsys.readouterr().out
    assert "validation position error" in printed and str(out) in printed
    meta = json.loads((out / "config.json").read_text())
    assert meta["grasp"]["bf16"] is True  # --bf16 over the smoke preset's fp32
    assert meta["val_frames"] > 0 and meta["validation"]["position_error_m"] > 0
    assert meta["recording"] == read_recording(data_folder).to_dict() and meta["n_arms"] == 2
    assert load_detector(out, cameras=("top",), input_size=SIZE).n_cameras == 1


def test_pretrain_grasp_flag_trains_the_detector_first(data_folder, tmp_path):
    run = tmp_path / "run"
    argv = ["train", "--policy", "gpa_act", "--data", str(data_folder), "--preset", "smoke"]
    assert cli([*argv, "--steps", "2", "--out", str(run), "--pretrain-grasp"]) == 0
    assert (run / "grasp" / "model.safetensors").is_file()
    assert load_run_config(run).grasp_checkpoint == str(run / "grasp")


def test_a_folder_with_an_old_manifest_still_trains(tmp_path):
    """A data folder from before the EnvConfig: loose fields in manifest.json, zero-padded names."""
    folder = tmp_path / "old"
    folder.mkdir()
    write_episodes(folder, lambda index: f"episode_{index:03d}.hdf5")
    old = {
        "task": "transfer_cube",
        "control_hz": 50,
        "cameras": ["top"],
        "image_size": list(SIZE),
        "physics": "act2023",
        "fast_render": True,
    }
    (folder / "manifest.json").write_text(json.dumps(old))
    assert read_recording(folder) == Recording(folder, ENV, 3)
    train(smoke("act", folder, tmp_path / "run", steps=2), show_progress=False)
    _, info = load_policy(tmp_path / "run")
    assert info["env"] == ENV and info["data"] == str(folder)


def format_1(meta):
    """A (format 2) checkpoint's config.json as format 1 wrote it: the recording as loose ``data``
    fields, ``state_dim`` / ``action_dim``, ``temporal_ensemble_coeff`` and ``num_workers``."""
    meta = copy.deepcopy(meta)
    recording = meta.pop("recording")
    env = recording["env"]
    settings = meta["train"]
    act, inference = settings["model"]["act"], settings["model"]["inference"]
    act["state_dim"], act["action_dim"] = act.pop("state_size"), act.pop("action_size")
    inference["temporal_ensemble_coeff"] = inference.pop("temporal_ensemble")
    settings["num_workers"] = settings.pop("loader_workers")
    data = {key: env[key] for key in ("task", "control_hz", "cameras", "image_size", "physics")}
    data["fast_render"] = RenderConfig(**env["render"]).is_fast
    data["folder"], data["episodes"] = recording["folder"], recording["episodes"]
    return {**meta, "format_version": 1, "data": data}


def test_a_format_1_checkpoint_loads_and_acts_the_same(data_folder, tmp_path):
    train(smoke("act", data_folder, tmp_path / "run", steps=2), show_progress=False)
    last = tmp_path / "run" / "checkpoints" / "last"
    meta = json.loads((last / "config.json").read_text())
    assert meta["format_version"] == 2
    policy, info = load_policy(last)
    old = format_1(meta)
    assert set(old) == {"format_version", "train", "data", "step"} and old["data"]["fast_render"] is True
    assert upgrade_metadata(old) == meta  # format 1 is read as the format 2 it came from
    (last / "config.json").write_text(json.dumps(old))
    old_policy, old_info = load_policy(last)
    assert old_info == info and old_info["env"] == read_recording(data_folder).env == ENV
    obs = observation()
    assert torch.equal(old_policy.predict_action_chunk(obs), policy.predict_action_chunk(obs))
    assert torch.equal(old_policy.select_action(obs), policy.select_action(obs))
