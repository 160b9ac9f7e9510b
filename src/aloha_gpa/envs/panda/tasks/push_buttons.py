"""push_buttons: press one, two or three coloured buttons in the named order, gripper closed.

RLBench's ``push_buttons`` (50 variations). Each of the three buttons is a square base on the table
(coloured per episode: "the button with the maroon base") and a round red cap on a vertical slide
joint with a spring (stiffness, damping; gravity-compensated so it rests exactly at 0); the buttons'
places are drawn per episode, at least 12 cm apart, each button turned uniformly in +-180 deg (RLBench
turns the whole task base +-180 deg and spawns each button turned +-180 deg in it).

Variations, as RLBench's task computes them: its colour list is RLBench's 20 colours without red and
lime, 18 colours; ``PERMUTATIONS`` lists the ordered
colour triples in ``itertools.permutations`` order, and variation ``v`` presses the first
``1 + v % 3`` colours of triple ``v // 3``. So the 50 variations use triples 0..16: every one starts
with maroon; triples 0..15 are (maroon, green, X) for X = blue, navy, ..., white in list order, and 16
is (maroon, blue, green). Buttons 0..count-1 get the named colours, the others distinct colours drawn
from the rest (as RLBench does).

Success, as RLBench's ``ConditionSet(order_matters=True)`` over one ``JointCondition`` per named
button: a button counts as pressed while its joint is more than ``PRESS_THRESHOLD`` (1 mm, the
PerAct/RVT fork's; stepjam's master uses 3 mm) from its rest, and :meth:`success` keeps a pointer to
the next named button, which moves on only while that button is pressed (checked after every step),
and once past the last button stays there. Pressing a named button out of turn does not count (it
must be pressed again in turn); pressing a distractor is ignored. Caps keep their red when pressed:
RLBench's ``step()`` would turn a cap green only once its condition returns ``(True, True)``, but
``JointCondition.condition_met`` always returns ``(met, False)`` (all three RLBench versions), so its
policies never see which buttons they have pressed, and neither do ours.

Script, per named button (RLBench's waypoint0/1, repeated: its ``_move_above_next_target`` moves
waypoint0 over the next button at the start of each repeat): 8 cm above the cap (collision-aware),
then down until the fingertips press the cap 5 mm (ignore_collisions); the move to the next
button starts at the press, so each button gives two keyframes, as RLBench's. (A lift back to the
first waypoint between them would make the input after it the same scene as the one before the
press, told apart only by the time channel, which RVT's proprio block nearly erases: README,
"Overfit check".)
"""

from __future__ import annotations

import itertools

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import TABLE_TOP_Z
from aloha_gpa.envs.panda.motion import Waypoint
from aloha_gpa.envs.panda.objects import BOX, CYLINDER, place_body, set_color, spawn_points
from aloha_gpa.envs.panda.physics import PandaPhysics
from aloha_gpa.envs.panda.task import COLORS, TaskDefinition, top_down_quaternion

BUTTON_COLORS = tuple((name, rgb) for name, rgb in COLORS if name not in ("red", "lime"))
"""RLBench's push_buttons colour list: its 20 colours without red and lime (18)."""
PERMUTATIONS = tuple(itertools.permutations(range(len(BUTTON_COLORS)), 3))
"""Ordered colour triples (indices into ``BUTTON_COLORS``), in RLBench's order."""
MAX_BUTTONS = 3
CAP_RGB = (1.0, 0.0, 0.0)
BASE_HALF = (0.035, 0.035, 0.0125)
CAP_RADIUS, CAP_HALF_HEIGHT = 0.02, 0.01
CAP_REST_Z = 2 * BASE_HALF[2]
"""The cap's centre above the base's bottom: its lower half sits in the base, its top 1 cm above it."""
CAP_TOP = CAP_REST_Z + CAP_HALF_HEIGHT
SPRING_STIFFNESS, SPRING_DAMPING = 300.0, 3.0
"""N/m and N s/m of each cap's slide joint (1.5 N at the scripted 5 mm press)."""
TRAVEL = 0.009
"""m: the cap's travel (its top stops 1 mm above the base)."""
PRESS_THRESHOLD = 0.001
"""m: a button counts as pressed past this (the PerAct/RVT fork's JointCondition)."""
PRESS_DEPTH = 0.005
"""m: how far the script presses a cap (the arm's ~3 mm overshoot stays inside the travel)."""
FINGERTIP_BELOW_TCP = 0.007
"""m: how far the closed fingertips reach past the TCP along the approach."""
ABOVE = 0.08
"""m: the TCP above a cap before pressing it (RLBench's waypoint0: 8.3 cm over the button)."""
SPAWN_X, SPAWN_Y, MIN_DISTANCE = (0.05, 0.35), (-0.25, 0.25), 0.12


class PushButtons(TaskDefinition):
    name = "push_buttons"
    variation_count = 50
    success_variant = (
        "RLBench's ConditionSet(order_matters) of JointConditions, at the PerAct/RVT fork's 1 mm "
        "(stepjam's master: 3 mm)"
    )
    initial_gripper_open = False

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        for i in range(MAX_BUTTONS):
            button = spec.worldbody.add_body(name=f"button{i}", pos=[0.1 * i, 0.3, TABLE_TOP_Z])
            button.add_geom(name=f"button{i}_base", type=BOX, size=list(BASE_HALF), pos=[0, 0, BASE_HALF[2]])
            cap = button.add_body(name=f"button{i}_cap", pos=[0, 0, CAP_REST_Z], gravcomp=1.0)
            cap.add_joint(
                name=f"button{i}_joint",
                type=mujoco.mjtJoint.mjJNT_SLIDE,
                axis=[0, 0, -1],
                range=[-0.001, TRAVEL],
                stiffness=[SPRING_STIFFNESS, 0, 0],
                damping=[SPRING_DAMPING, 0, 0],
            )
            cap.add_geom(
                name=f"button{i}_cap",
                type=CYLINDER,
                size=[CAP_RADIUS, CAP_HALF_HEIGHT, 0],
                mass=0.02,
                rgba=[*CAP_RGB, 1.0],
            )
            # the cap's lower half sits in its base, and MuJoCo's parent-child filter skips bodies
            # welded to the world: exclude the pair explicitly
            spec.add_exclude(bodyname1=f"button{i}", bodyname2=f"button{i}_cap")

    def initialize(self, physics: PandaPhysics, random: np.random.RandomState, variation: int) -> None:
        self.colours = variation_colours(variation)
        spare = [i for i in range(len(BUTTON_COLORS)) if BUTTON_COLORS[i][0] not in self.colours]
        extra = random.choice(len(spare), size=MAX_BUTTONS - len(self.colours), replace=False)
        names = list(self.colours) + [BUTTON_COLORS[spare[k]][0] for k in extra]
        for i, point in enumerate(spawn_points(random, MAX_BUTTONS, SPAWN_X, SPAWN_Y, MIN_DISTANCE)):
            place_body(physics, f"button{i}", np.array([*point, TABLE_TOP_Z]), random.uniform(-np.pi, np.pi))
            physics.data.qpos[physics.model.ptr.joint(f"button{i}_joint").qposadr[0]] = 0.0
            set_color(physics, [f"button{i}_base"], dict(BUTTON_COLORS)[names[i]])
            set_color(physics, [f"button{i}_cap"], CAP_RGB)
        self.button_colours = tuple(names)
        self.next_button = 0

    def descriptions(self, variation: int) -> tuple[str, ...]:
        first, *rest = variation_colours(variation)
        push = f"push the {first} button" + "".join(f", then push the {c} button" for c in rest)
        press = f"press the {first} button" + "".join(f", then press the {c} button" for c in rest)
        base = f"push down the button with the {first} base" + "".join(f", then the {c} one" for c in rest)
        return push, press, base

    def pressed(self, physics: PandaPhysics) -> list[bool]:
        """Whether each button's cap is down past the threshold now."""
        return [physics.joint_value(f"button{i}_joint") > PRESS_THRESHOLD for i in range(MAX_BUTTONS)]

    def success(self, physics: PandaPhysics) -> bool:
        pressed = self.pressed(physics)
        while self.next_button < len(self.colours) and pressed[self.next_button]:
            self.next_button += 1
        return self.next_button == len(self.colours)

    def waypoints(self, physics: PandaPhysics) -> list[Waypoint]:
        quat = top_down_quaternion(0.0)
        script: list[Waypoint] = []
        for i in range(len(self.colours)):
            top = physics.body_position(f"button{i}") + [0.0, 0.0, CAP_TOP]
            press = top + [0.0, 0.0, FINGERTIP_BELOW_TCP - PRESS_DEPTH]
            above = top + [0.0, 0.0, ABOVE]
            script += [Waypoint(above, quat, False, False), Waypoint(press, quat, False, True)]
        return script


def variation_colours(variation: int) -> tuple[str, ...]:
    """The colours to press, in order, for ``variation`` (RLBench's mapping, module docstring)."""
    triple = PERMUTATIONS[variation // MAX_BUTTONS]
    return tuple(BUTTON_COLORS[k][0] for k in triple[: 1 + variation % MAX_BUTTONS])
