"""Panda keyframe episodes: recording, the file layout, frames, determinism, resuming and bad files."""

import json
import re
import shutil

import h5py
import numpy as np
import pytest

from aloha_gpa.data import EpisodeFormatError
from aloha_gpa.data.keyframe.episode import (
    FORMAT,
    is_keyframe_file,
    read_keyframe_episode,
    write_keyframe_episode,
)
from aloha_gpa.data.keyframe.generate import KeyframeGenerateConfig, generate_keyframes
from aloha_gpa.data.keyframe.heuristic import discover_keyframes
from aloha_gpa.envs import EnvConfig, RenderConfig
from aloha_gpa.envs.panda.cameras import depth_to_points
from aloha_gpa.envs.panda.loading import task_definition
from aloha_gpa.geometry import SCENE_BOUNDS

ENV = EnvConfig("meat_off_grill", render=RenderConfig.fast(), cameras=("front", "wrist"))
SIZE = (128, 128)


def config(out, **overrides) -> KeyframeGenerateConfig:
    """Two episodes of meat_off_grill (both variations), front and wrist cameras, fast look."""
    settings = {"env": ENV, "out": out, "episodes": 2}
    settings.update(overrides)
    return KeyframeGenerateConfig(**settings)


def record(out, **overrides) -> dict:
    return generate_keyframes(config(out, **overrides), show_progress=False)


def contents(path) -> dict:
    """Every dataset and attribute of an HDF5 file, by name (attributes as ``<group>@<name>``)."""
    values = {}

    def keep(name, item):
        if isinstance(item, h5py.Dataset):
            values[name] = item[()]
        for key, value in item.attrs.items():
            values[f"{name}@{key}"] = value

    with h5py.File(path, "r") as file:
        values.update({f"@{key}": value for key, value in file.attrs.items()})
        file.visititems(keep)
    return values


def assert_same_files(first, second, names=("episode_0.hdf5", "episode_1.hdf5")):
    for name in names:
        a, b = contents(first / name), contents(second / name)
        assert sorted(a) == sorted(b), name
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{name}: {key}")


def kept(manifest) -> list[bool]:
    return [episode["kept_from_earlier_run"] for episode in manifest["episodes"]]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Two recorded meat_off_grill demos (variations 0 and 1) and their manifest."""
    out = tmp_path_factory.mktemp("keyframes")
    return out, record(out)


@pytest.fixture(scope="module")
def episode(recorded):
    return read_keyframe_episode(recorded[0] / "episode_0.hdf5")


@pytest.fixture
def copy_of(recorded, tmp_path):
    """A private copy of the recorded folder (tests that rerun or edit files use it)."""
    folder = tmp_path / "copy"
    shutil.copytree(recorded[0], folder)
    return folder


def test_recording_writes_one_file_per_episode_and_a_manifest(recorded):
    """Two episode files and manifest.json, which lists both as freshly recorded successes."""
    out, manifest = recorded
    assert sorted(p.name for p in out.iterdir()) == ["episode_0.hdf5", "episode_1.hdf5", "manifest.json"]
    assert json.loads((out / "manifest.json").read_text()) == json.loads(json.dumps(manifest))
    assert [e["file"] for e in manifest["episodes"]] == ["episode_0.hdf5", "episode_1.hdf5"]
    assert [e["success"] for e in manifest["episodes"]] == [True, True]
    assert kept(manifest) == [False, False]
    assert manifest["suite"] == "panda" and manifest["variations"] == [0, 1]
    assert all(is_keyframe_file(out / e["file"]) for e in manifest["episodes"])


def test_metadata_reads_back(recorded):
    """task, variation, seed, descriptions, success and the EnvConfig survive the round trip."""
    out, manifest = recorded
    definition = task_definition("meat_off_grill")
    for entry in manifest["episodes"]:
        episode = read_keyframe_episode(out / entry["file"])
        assert (episode.task, episode.variation, episode.seed) == (
            "meat_off_grill",
            entry["variation"],
            entry["seed"],
        )
        assert episode.success is True
        assert episode.descriptions == tuple(definition.descriptions(episode.variation))
        assert episode.descriptions and all(isinstance(d, str) and d for d in episode.descriptions)
        assert episode.cameras == ("front", "wrist")
        expected = ENV.replace(seed=None, variation=None).to_dict()  # the episode's are attributes
        assert episode.env == expected | {
            "render": {"shadows": False, "reflections": True, "multisampling": False, "shadow_size": None}
        }
        assert len(episode) == entry["frames"] and len(episode.keyframe_steps) == entry["keyframes"]


def test_episode_i_demonstrates_variation_i_mod_2(recorded):
    """Episodes cycle through the task's variations: chicken (0), then steak (1)."""
    out, manifest = recorded
    variations = [read_keyframe_episode(out / e["file"]).variation for e in manifest["episodes"]]
    assert variations == [0, 1] == [i % 2 for i in range(2)]
    assert "chicken" in read_keyframe_episode(out / "episode_0.hdf5").descriptions[0]
    assert "steak" in read_keyframe_episode(out / "episode_1.hdf5").descriptions[0]


def test_keyframe_actions_are_rvt_actions(episode):
    """(K, 9) actions: xyz in the workspace cube, unit wxyz quaternions, two 0/1 flags."""
    actions = episode.keyframe_actions
    assert actions.shape == (len(episode.keyframe_steps), 9) and len(actions) > 0
    np.testing.assert_allclose(np.linalg.norm(actions[:, 3:7], axis=1), 1.0, atol=1e-9)
    assert set(np.unique(actions[:, 7:9])) <= {0.0, 1.0}
    assert np.all(actions[:, :3] >= SCENE_BOUNDS[:3]) and np.all(actions[:, :3] <= SCENE_BOUNDS[3:])


def test_low_dim_trajectory_shapes(episode):
    """One row per frame of every low-dim array."""
    length = len(episode)
    shapes = {key: value.shape for key, value in episode.low_dim.items()}
    assert shapes == {
        "joint_positions": (length, 7),
        "joint_velocities": (length, 7),
        "tcp_pose": (length, 7),
        "gripper_open": (length,),
        "finger_positions": (length, 2),
        "low_dim_state": (length, 4),
    }


def test_peract_heuristic_finds_the_stored_keyframes(recorded):
    """discover_keyframes on the stored velocities and gripper gives exactly the stored steps."""
    out, _ = recorded
    for name in ("episode_0.hdf5", "episode_1.hdf5"):
        episode = read_keyframe_episode(out / name)
        assert (
            discover_keyframes(episode.joint_velocities, episode.gripper_open)
            == episode.keyframe_steps.tolist()
        )


def test_image_steps_are_the_first_every_tenth_and_every_keyframe(episode):
    """frames/steps = {0} | every 10th frame | the keyframes, sorted."""
    steps = episode.image_steps.tolist()
    assert steps == sorted({0, *range(0, len(episode), 10), *episode.keyframe_steps.tolist()})
    assert steps[0] == 0 and set(episode.keyframe_steps.tolist()) <= set(steps)


def test_frame_gives_images_depth_clouds_and_camera_matrices(episode):
    """frame(step): the step's low-dim row, rgb uint8, depth float32 and the cloud of that depth."""
    step = int(episode.keyframe_steps[2])
    frame = episode.frame(step)
    with h5py.File(episode.path) as file:
        far = float(file["frames"].attrs["far"])
    for key, values in episode.low_dim.items():
        np.testing.assert_array_equal(frame[key], values[step])
    for camera in ("front", "wrist"):
        rgb, depth = frame["rgb"][camera], frame["depth"][camera]
        assert rgb.shape == (*SIZE, 3) and rgb.dtype == np.uint8 and rgb.max() > 0
        assert depth.shape == SIZE and depth.dtype == np.float32 and np.all(depth > 0)
        intrinsic, extrinsic = frame["intrinsics"][camera], frame["extrinsics"][camera]
        assert intrinsic.shape == (3, 3) and extrinsic.shape == (4, 4)
        np.testing.assert_allclose(extrinsic[3], [0, 0, 0, 1])
        cloud = frame["point_cloud"][camera]
        assert cloud.shape == (*SIZE, 3) and cloud.dtype == np.float32
        np.testing.assert_array_equal(cloud, depth_to_points(depth, intrinsic, extrinsic, far))
        assert np.isfinite(cloud).all(axis=-1).any()
    assert set(frame) == {*episode.low_dim, "rgb", "depth", "point_cloud", "intrinsics", "extrinsics"}


def test_each_frame_is_one_compressed_chunk(episode):
    """An item reads one frame: one chunk per frame, so a read decompresses that frame only."""
    with h5py.File(episode.path) as file:
        for kind in ("rgb", "depth"):
            for camera in ("front", "wrist"):
                images = file[f"frames/{kind}/{camera}"]
                assert images.chunks == (1, *images.shape[1:]) and images.compression == "lzf"


def test_extrinsics_are_per_frame(episode):
    """The wrist camera moves with the arm between two frames; the front camera does not."""
    first, later = episode.frame(0), episode.frame(int(episode.keyframe_steps[0]))
    assert not np.allclose(first["extrinsics"]["wrist"], later["extrinsics"]["wrist"])
    np.testing.assert_array_equal(first["extrinsics"]["front"], later["extrinsics"]["front"])
    assert not np.array_equal(first["rgb"]["wrist"], later["rgb"]["wrist"])


def test_frame_of_a_step_without_images_is_an_error_naming_the_step(episode):
    """A step that has no images is a ValueError naming it."""
    step = next(s for s in range(len(episode)) if s not in episode.image_steps)
    with pytest.raises(ValueError, match=rf"^step: {step} has no images in .*episode_0\.hdf5"):
        episode.frame(step)
    with pytest.raises(ValueError, match=r"^step: -1 has no images"):
        episode.frame(-1)


def test_same_config_twice_gives_identical_files(recorded, tmp_path):
    """Recording is deterministic: every dataset and attribute is equal in a second folder."""
    out, manifest = recorded
    again = record(tmp_path / "again")
    assert [e["seed"] for e in again["episodes"]] == [e["seed"] for e in manifest["episodes"]]
    assert_same_files(out, tmp_path / "again")


def test_resume_rerecords_only_the_missing_file(recorded, copy_of):
    """Deleting episode_1 and rerunning re-records it alone, into the same arrays as before."""
    (copy_of / "episode_1.hdf5").unlink()
    manifest = record(copy_of)
    assert kept(manifest) == [True, False]
    assert manifest["seeds_tried"] == 2 and manifest["timings"]["mean_record_s"] > 0
    assert_same_files(recorded[0], copy_of)


def test_files_that_held_the_episodes_seed_in_env_are_kept(recorded, copy_of):
    """Files written before the env attribute dropped the episode's seed and variation still count."""
    path = copy_of / "episode_1.hdf5"
    with h5py.File(path, "r+") as file:
        env = json.loads(file.attrs["env"])
        file.attrs["env"] = json.dumps(env | {"seed": int(file.attrs["seed"]), "variation": 1})
    assert kept(record(copy_of)) == [True, True]


def test_rerun_removes_stale_temporary_files_and_keeps_everything(recorded, copy_of):
    """A half-written ``episode_0.hdf5.tmp-123`` is removed; the complete files are kept."""
    stale = copy_of / "episode_0.hdf5.tmp-123"
    stale.write_bytes(b"half an episode")
    manifest = record(copy_of)
    assert not stale.exists() and kept(manifest) == [True, True]
    assert manifest["timings"]["mean_record_s"] is None
    assert_same_files(recorded[0], copy_of)


def test_changing_the_cameras_rerecords_every_file(copy_of):
    """Files recorded with other cameras are not reused."""
    manifest = record(copy_of, env=ENV.replace(cameras=("front",)))
    assert kept(manifest) == [False, False]
    assert [read_keyframe_episode(copy_of / e["file"]).cameras for e in manifest["episodes"]] == [
        ("front",)
    ] * 2


@pytest.mark.parametrize("change", [{"all_frames": True}, {"image_every": 5}])
def test_changing_the_image_frames_rerecords_every_file(copy_of, change):
    """Files whose frames/steps another image_every or all_frames would change are not reused."""
    manifest = record(copy_of, **change)
    assert kept(manifest) == [False, False]


def test_all_frames_stores_images_at_every_frame(tmp_path):
    """all_frames=True: frames/steps is every frame, and each camera has one image per frame."""
    record(tmp_path, env=ENV.replace(cameras=("front",), image_size=(32, 32)), episodes=1, all_frames=True)
    episode = read_keyframe_episode(tmp_path / "episode_0.hdf5")
    np.testing.assert_array_equal(episode.image_steps, np.arange(len(episode)))
    with h5py.File(episode.path) as file:
        assert file["frames/rgb/front"].shape == (len(episode), 32, 32, 3)
        assert file["frames/depth/front"].shape == (len(episode), 32, 32)
    assert episode.frame(1)["rgb"]["front"].shape == (32, 32, 3)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"env": EnvConfig("transfer_cube")}, r"^env: expected an EnvConfig of a Panda task"),
        ({"variations": (2,)}, r"^variations: expected values in \[0, 2\) for meat_off_grill, got \[2\]"),
        ({"variations": (-1, 0)}, r"^variations: .*got \[-1\]"),
        ({"variations": ()}, r"^variations: .*got \[\]"),
        ({"episodes": 0}, r"episodes.*expected >= 1"),
        ({"image_every": 0}, r"image_every.*expected >= 1"),
        ({"compression": "zstd"}, r"^compression: 'zstd'; allowed: \['none', 'lzf', 'gzip'\]"),
    ],
)
def test_config_errors_name_the_field(tmp_path, overrides, message):
    """Bad settings are one-line ValueErrors naming the field, raised before anything is written."""
    with pytest.raises(ValueError, match=message):
        config(tmp_path / "out", **overrides)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("variation", [0.5, True])
def test_non_integer_variations_are_rejected(tmp_path, variation):
    """A variation that is not an integer is an error naming variations."""
    with pytest.raises(ValueError, match=r"^variations: "):
        config(tmp_path, variations=(variation,))


def test_config_defaults_cover_every_variation(tmp_path):
    """variations=None means all of the task's; the EnvConfig's own seed and variation are dropped."""
    made = KeyframeGenerateConfig(env=ENV.replace(seed=5, variation=1), out=str(tmp_path))
    assert made.variations == (0, 1) and made.env.seed is None and made.env.variation is None
    assert made.out == tmp_path and [made.variation_of(i) for i in range(3)] == [0, 1, 0]
    assert made.seeds_of(3)[:3] == [3, 103, 203]


def edit(path, change):
    with h5py.File(path, "r+") as file:
        change(file)


def replace(key, value):
    def change(file):
        del file[key]
        file[key] = value

    return change


def delete(key):
    def change(file):
        del file[key]

    return change


def delete_attribute(name):
    def change(file):
        del file.attrs[name]

    return change


def set_attribute(name, value):
    def change(file):
        file.attrs[name] = value

    return change


def last_keyframe_past_the_end(file):
    steps = file["keyframes/steps"][()]
    steps[-1] = len(file["low_dim/gripper_open"])
    file["keyframes/steps"][...] = steps


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (delete("low_dim/tcp_pose"), "low_dim/tcp_pose: expected a dataset, found nothing (missing key)"),
        (replace("low_dim/tcp_pose", np.zeros((5, 6))), "low_dim/tcp_pose: expected float (T, 7)"),
        (replace("low_dim/gripper_open", np.zeros(3)), "low_dim/gripper_open: expected length"),
        (replace("keyframes/actions", np.zeros((8, 8))), "keyframes/actions: expected shape ("),
        (replace("keyframes/actions", np.zeros((3, 9))), "keyframes/actions: expected shape ("),
        (last_keyframe_past_the_end, "keyframes/steps: expected increasing frames in [0, "),
        (delete_attribute("seed"), "attrs['seed']: expected a keyframe-episode attribute, found nothing"),
        (delete_attribute("format"), "attrs['format']: expected 'aloha_gpa/keyframe-episode', found None"),
        (
            set_attribute("format", "aloha_gpa/episode"),
            "attrs['format']: expected 'aloha_gpa/keyframe-episode'",
        ),
        (set_attribute("descriptions", "not json ["), "attrs['descriptions']: expected JSON"),
        (set_attribute("schema_version", 99), "attrs['schema_version']: expected <= 1, found 99"),
        (delete("frames/depth/wrist"), "frames/depth/wrist: expected a dataset, found nothing (missing key)"),
        (delete("frames/intrinsics/front"), "frames/intrinsics/front: expected a dataset"),
        (replace("frames/extrinsics/front", np.zeros((2, 4, 4))), "frames/extrinsics/front: expected "),
        (delete("frames/rgb"), "frames/rgb: expected a group of camera images"),
        (delete("frames/steps"), "frames/steps: expected a dataset"),
    ],
)
def test_malformed_files_are_one_line_errors_naming_file_and_field(episode, tmp_path, change, field):
    """Each defect is an EpisodeFormatError: one line, starting with the file, naming the field."""
    path = tmp_path / "episode_0.hdf5"
    shutil.copy(episode.path, path)
    edit(path, change)
    with pytest.raises(EpisodeFormatError, match=f"^{re.escape(f'{path}: {field}')}") as error:
        read_keyframe_episode(path)
    assert "\n" not in str(error.value)


@pytest.mark.parametrize(
    ("make", "message"),
    [("missing", "file not found"), ("text", "not an HDF5 file"), ("empty", "not an HDF5 file")],
)
def test_unreadable_files_are_one_line_errors(tmp_path, make, message):
    """A missing file, a text file and an empty file: EpisodeFormatError naming the file."""
    path = tmp_path / "episode_0.hdf5"
    if make == "text":
        path.write_text("not an episode")
    elif make == "empty":
        path.write_bytes(b"")
    with pytest.raises(EpisodeFormatError, match=f"^{re.escape(str(path))}: {message}"):
        read_keyframe_episode(path)
    assert not is_keyframe_file(path)


def test_image_steps_out_of_range_are_a_format_error(episode, tmp_path):
    """frames/steps past the last frame is an EpisodeFormatError naming frames/steps."""
    path = tmp_path / "episode_0.hdf5"
    shutil.copy(episode.path, path)

    def past_the_end(file):
        steps = file["frames/steps"][()]
        steps[-1] = len(episode)
        file["frames/steps"][...] = steps

    edit(path, past_the_end)
    with pytest.raises(EpisodeFormatError, match=f"^{re.escape(f'{path}: frames/steps')}"):
        read_keyframe_episode(path)


def test_is_keyframe_file_tells_keyframe_files_from_aloha_episodes(episode, episode_file):
    """Only files tagged with the keyframe format count (an ALOHA episode file does not)."""
    assert is_keyframe_file(episode.path)
    assert not is_keyframe_file(episode_file)
    with h5py.File(episode.path) as file:
        assert file.attrs["format"] == FORMAT


def test_write_leaves_nothing_when_it_fails(episode, tmp_path):
    """A write that fails midway leaves neither the file nor its temporary."""
    path = tmp_path / "episode_0.hdf5"
    frames = {"steps": episode.image_steps, "rgb": {}}  # no "far": fails after the low-dim arrays
    with pytest.raises(KeyError, match="far"):
        write_keyframe_episode(
            path,
            {"task": "meat_off_grill"},
            episode.low_dim,
            episode.keyframe_steps,
            episode.keyframe_actions,
            frames,
        )
    assert list(tmp_path.iterdir()) == []
