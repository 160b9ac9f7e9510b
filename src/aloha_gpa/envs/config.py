"""``EnvConfig``: one environment's settings, checked once against its suite; ``RenderConfig``.

Everything that makes an environment (``envs.load``, the gymnasium env, recording, evaluation)
takes an ``EnvConfig``, and episode folders and checkpoints store it as JSON, so the settings
travel as one value instead of a bundle of keyword arguments. Unset fields take the suite's
defaults, which are spelled only in the suite.
"""

from __future__ import annotations

import dataclasses
import numbers
from dataclasses import dataclass, field
from typing import Any

from aloha_gpa.envs.suite import Suite, suite_of

DEFAULT_SHADOW_SIZE = 1024
"""Shadow-map side (texels) of the default look: the ALOHA scene asks for 4096, whose frames a
1024 map matches at 48 dB PSNR (visually the same) while rendering 1.5x faster on a CPU
renderer (``benchmarks/render_look.py``)."""

MAX_SHADOW_SIZE = 16384
"""The largest texture side OpenGL implementations commonly allow (Mesa's llvmpipe: 16384)."""


@dataclass(frozen=True)
class RenderConfig:
    """How camera images are drawn. The defaults keep the scene's look (see ``shadow_size``).

    Attributes:
        shadows: draw shadow maps (the scene's lights cast them); about half a frame's cost here.
        reflections: draw reflections of reflective materials.
        multisampling: keep the scene's 4x anti-aliasing (``visual/quality/offsamples``).
        shadow_size: side of the shadow map in texels (``visual/quality/shadowsize``); ``None``
            keeps the scene's own (ALOHA: 4096, what configurations from before this field
            meant). Stored as ``None`` when ``shadows`` is off, where it changes nothing.
    """

    shadows: bool = True
    reflections: bool = True
    multisampling: bool = True
    shadow_size: int | None = DEFAULT_SHADOW_SIZE

    def __post_init__(self) -> None:
        size = self.shadow_size
        if size is not None and (not _is_integer(size) or not 1 <= size <= MAX_SHADOW_SIZE):
            raise ValueError(
                f"shadow_size: expected None or an integer in [1, {MAX_SHADOW_SIZE}], got {size!r}"
            )
        object.__setattr__(self, "shadow_size", int(size) if self.shadows and size is not None else None)

    @classmethod
    def fast(cls) -> RenderConfig:
        """Shadows and multisampling off: frames about 6x cheaper than the default, flatter (33 dB)."""
        return cls(shadows=False, reflections=True, multisampling=False)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> RenderConfig:
        """The config stored as ``values``; one saved before ``shadow_size`` existed keeps the
        scene's own shadow map, as it did then."""
        try:
            return cls(**{"shadow_size": None, **values})
        except TypeError as error:
            raise ValueError(f"render: {error}") from None

    @property
    def is_fast(self) -> bool:
        """Whether this is :meth:`fast`'s look."""
        return self == RenderConfig.fast()


def _allowed(name: str, value: Any, allowed: tuple, problem: str) -> None:
    if value not in allowed:
        raise ValueError(f"{name}: {problem.format(value=value)}; allowed: {list(allowed)}")


def _is_integer(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _check_image_size(image_size: Any) -> tuple[int, int]:
    try:
        height, width = (int(v) for v in image_size)
    except (TypeError, ValueError):
        raise ValueError(f"image_size: expected (height, width), got {image_size!r}") from None
    if height <= 0 or width <= 0 or (height, width) != tuple(image_size):
        raise ValueError(f"image_size: expected two positive integers, got {image_size!r}")
    return height, width


def _check_cameras(cameras: Any, suite: Suite) -> tuple[str, ...]:
    cameras = (cameras,) if isinstance(cameras, str) else tuple(cameras)
    unknown = [camera for camera in cameras if camera not in suite.cameras]
    if unknown:
        raise ValueError(f"cameras: unknown camera(s) {unknown}; allowed: {list(suite.cameras)}")
    if len(set(cameras)) != len(cameras):
        raise ValueError(f"cameras: each camera may appear once, got {list(cameras)}")
    return cameras


def _check_variation(variation: Any, count: int) -> int | None:
    if variation is None:
        return None
    if not _is_integer(variation) or not 0 <= variation < count:
        raise ValueError(f"variation: expected None or an integer in [0, {count}), got {variation!r}")
    return int(variation)


@dataclass(frozen=True)
class EnvConfig:
    """One environment: which task and how it is simulated, controlled and rendered.

    Fields left ``None`` take the task's suite's defaults on construction; every field is then
    checked against the suite (``ValueError`` naming the field, the value and what is allowed).

    Attributes:
        task: a task of any suite (task names are unique across suites).
        mode: control mode (ALOHA: ``joint`` or ``ee``).
        control_hz: control rate (ALOHA: 50 or 100).
        cameras: cameras rendered into ``observation["images"]``, in this order; ``()`` renders none.
        image_size: (height, width) of every image.
        physics: physics profile (ALOHA: ``act2023`` or ``current``).
        render: image quality.
        seed: seed of the task's RNG (the object poses); ``None`` draws fresh entropy.
        variation: the task variation (0 .. its count - 1); ``None``: drawn per episode by the
            task's RNG where a task has several, 0 otherwise.
    """

    task: str
    mode: str | None = None
    control_hz: int | None = None
    cameras: tuple[str, ...] | None = None
    image_size: tuple[int, int] | None = None
    physics: str | None = None
    render: RenderConfig = field(default_factory=RenderConfig)
    seed: int | None = None
    variation: int | None = None

    def __post_init__(self) -> None:
        suite = suite_of(self.task)
        values = {
            "mode": suite.modes[0] if self.mode is None else self.mode,
            "control_hz": suite.control_rates[0] if self.control_hz is None else self.control_hz,
            "cameras": suite.default_cameras if self.cameras is None else self.cameras,
            "image_size": suite.default_image_size if self.image_size is None else self.image_size,
            "physics": suite.physics_profiles[0] if self.physics is None else self.physics,
        }
        _allowed("mode", values["mode"], suite.modes, "unknown mode {value!r}")
        if not _is_integer(values["control_hz"]):
            raise ValueError(f"control_hz: expected an integer, got {values['control_hz']!r}")
        values["control_hz"] = int(values["control_hz"])
        _allowed("control_hz", values["control_hz"], suite.control_rates, "{value!r} is not supported")
        _allowed("physics", values["physics"], suite.physics_profiles, "unknown profile {value!r}")
        values["cameras"] = _check_cameras(values["cameras"], suite)
        values["image_size"] = _check_image_size(values["image_size"])
        if not isinstance(self.render, RenderConfig):
            raise ValueError(f"render: expected a RenderConfig, got {type(self.render).__name__}")
        if self.seed is not None and (not _is_integer(self.seed) or self.seed < 0):
            raise ValueError(f"seed: expected None or an integer >= 0, got {self.seed!r}")
        values["seed"] = None if self.seed is None else int(self.seed)
        values["variation"] = _check_variation(self.variation, suite.variation_count(self.task))
        for name, value in values.items():
            object.__setattr__(self, name, value)

    @property
    def suite(self) -> Suite:
        """The suite this task belongs to."""
        return suite_of(self.task)

    @property
    def steps(self) -> int:
        """Episode length in control steps."""
        return self.suite.steps(self.control_hz)

    @property
    def state_size(self) -> int:
        """Width of ``qpos`` in this mode."""
        return self.suite.state_sizes[self.mode]

    @property
    def action_size(self) -> int:
        """Width of an action in this mode."""
        return self.suite.action_sizes[self.mode]

    def replace(self, **changes: Any) -> EnvConfig:
        """A copy with ``changes`` applied (and checked)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (tuples become lists)."""
        values = dataclasses.asdict(self)
        values["cameras"], values["image_size"] = list(self.cameras), list(self.image_size)
        return values

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> EnvConfig:
        """Inverse of :meth:`to_dict`; unknown fields are an error naming them."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"EnvConfig: unknown field(s) {unknown}; allowed: {sorted(names)}")
        values = dict(values)
        if isinstance(values.get("render"), dict):
            values["render"] = RenderConfig.from_dict(values["render"])
        for name in ("cameras", "image_size"):
            if values.get(name) is not None:
                values[name] = tuple(values[name])
        return cls(**values)
