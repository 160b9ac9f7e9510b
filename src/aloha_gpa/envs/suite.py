"""What a suite is (``Suite``) and the registry of suites (``SUITES``), loaded lazily.

A suite is one family of environments (ALOHA's bimanual tasks, the Panda keyframe suite) in its own
package under ``aloha_gpa.envs``. The package's ``__init__`` defines ``SUITE``, a plain description
that imports no scene and no simulator; the heavy modules load only when ``Suite.build`` makes an
environment. Adding a suite means adding its package and one line to :data:`SUITE_MODULES`.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    from dm_control.rl import control

    from aloha_gpa.envs.config import EnvConfig


class Stage(NamedTuple):
    """One reward stage of a task: its number (1..), a short name and what it requires."""

    number: int
    name: str
    description: str


@dataclass(frozen=True)
class Suite:
    """A family of environments, described without loading any of them.

    Attributes:
        name: the suite's name (the key in :data:`SUITES`).
        tasks: task names; unique across suites, so a task name picks its suite.
        modes: control modes; the first is the default.
        cameras: every camera the scenes define.
        default_cameras: cameras rendered when none are asked for.
        control_rates: supported control rates (Hz); the first is the default.
        default_image_size: (height, width) of images when none is asked for.
        physics_profiles: physics profile names; the first is the default.
        state_sizes: width of the proprioceptive state (``qpos``) per mode.
        action_sizes: width of the action per mode.
        episode_duration_s: episode length in seconds.
        stages: the reward stages of each task, in order; reaching the last is success.
        builder: ``"module:function"`` that makes a dm_control ``Environment`` from an
            :class:`~aloha_gpa.envs.config.EnvConfig`; its task has ``progress`` and ``close()``.
        variations: the number of variations of each task that has more than one.
    """

    name: str
    tasks: tuple[str, ...]
    modes: tuple[str, ...]
    cameras: tuple[str, ...]
    default_cameras: tuple[str, ...]
    control_rates: tuple[int, ...]
    default_image_size: tuple[int, int]
    physics_profiles: tuple[str, ...]
    state_sizes: Mapping[str, int]
    action_sizes: Mapping[str, int]
    episode_duration_s: float
    stages: Mapping[str, tuple[Stage, ...]]
    builder: str
    variations: Mapping[str, int] = field(default_factory=dict)

    def variation_count(self, task: str) -> int:
        """How many variations ``task`` has (1 unless :attr:`variations` says otherwise)."""
        return self.variations.get(task, 1)

    def steps(self, control_hz: int) -> int:
        """Episode length in control steps at ``control_hz``."""
        return round(self.episode_duration_s * control_hz)

    def max_stage(self, task: str) -> int:
        """The last reward stage of ``task`` (reaching it is success)."""
        return len(self.stages[task])

    def build(self, config: EnvConfig) -> control.Environment:
        """Make the environment ``config`` describes (imports the suite's simulator modules)."""
        module, function = self.builder.split(":")
        return getattr(importlib.import_module(module), function)(config)


SUITE_MODULES = {"aloha": "aloha_gpa.envs.aloha", "panda": "aloha_gpa.envs.panda"}
"""Suite name -> the package whose ``SUITE`` describes it."""


class _Suites(Mapping[str, Suite]):
    """``SUITES[name]`` imports the suite's (light) package on first use."""

    def __init__(self, modules: Mapping[str, str]) -> None:
        self._modules = dict(modules)
        self._loaded: dict[str, Suite] = {}

    def __getitem__(self, name: str) -> Suite:
        if name not in self._loaded:
            self._loaded[name] = importlib.import_module(self._modules[name]).SUITE
        return self._loaded[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._modules)

    def __len__(self) -> int:
        return len(self._modules)

    def replace(self, suite: Suite) -> None:
        """Swap in a changed description of a known suite (one that gained a task)."""
        if suite.name not in self._modules:
            raise ValueError(f"suite: unknown suite {suite.name!r}; allowed: {list(self._modules)}")
        self._loaded[suite.name] = suite


SUITES: Mapping[str, Suite] = _Suites(SUITE_MODULES)
"""Every suite by name."""


def suite_of(task: str) -> Suite:
    """The suite a task belongs to; ``ValueError`` naming every known task otherwise."""
    for suite in SUITES.values():
        if task in suite.tasks:
            return suite
    known = [name for suite in SUITES.values() for name in suite.tasks]
    raise ValueError(f"task: unknown task {task!r}; allowed: {known}")
