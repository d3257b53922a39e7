"""assembling-kits-seq (CLIPort): put five coloured shapes into their matching holes of a kit, one per step."""

from __future__ import annotations

import numpy as np

from cliport6d.actions import KeypointSequence, pick_place
from cliport6d.colors import color_pool, rgba
from cliport6d.geometry import Pose, wrap_angle
from cliport6d.sim.gripper import GRASP_BELOW_TOP, choose_grasp, finger_clearance
from cliport6d.sim.layout import Layout
from cliport6d.sim.objects import actor_pose, yaw_quat
from cliport6d.sim.shapes import build_board, build_shape, make_shape, rot2, shape_set, yaw_error
from cliport6d.task import Task, register_task

N_OBJECTS = 5
SHAPE_HEIGHT = 0.02
BOARD_HALF = (0.17, 0.12, 0.0025)  # CLIPort's 0.28 x 0.2 kit, scaled by 1.2 for the Panda's fingers
BOARD_TOP = 2 * BOARD_HALF[2]
BOARD_COLOR = [0.76, 0.70, 0.60, 1.0]
HOLE_COLOR = [0.2, 0.2, 0.2, 1.0]
HOLE_SCALE = 1.1  # footprints drawn 10 % larger than the shapes
HOLES = 1.2 * np.array([[-0.09, 0.045], [0.0, 0.045], [0.09, 0.045], [-0.045, -0.045], [0.045, -0.045]])
POS_TOL = 0.015  # metres (Ravens: 1 cm; the executor places to about 5 mm, up to 1 cm)
YAW_TOL = np.deg2rad(15)  # modulo the shape's symmetry (Ravens)
PLACE_DROP = 0.003


def spatial_descriptors(positions: np.ndarray, shapes: list[str]) -> list[str]:
    """CLIPort's words for holes whose shape appears more than once: "top" / "bottom" when a hole's
    x is below / above all its twins' (and x dominates), else "left" / "right" by y, else "middle";
    "" for unique shapes. World frame: x away from the robot, y to its left."""
    out = []
    for i, (p, s) in enumerate(zip(positions, shapes)):
        others = [positions[j] for j, t in enumerate(shapes) if j != i and t == s]
        if not others:
            out.append("")
        elif all(p[0] < o[0] and abs(p[0] - o[0]) > abs(p[1] - o[1]) for o in others):
            out.append("top ")
        elif all(p[0] > o[0] and abs(p[0] - o[0]) > abs(p[1] - o[1]) for o in others):
            out.append("bottom ")
        elif all(p[1] < o[1] for o in others):
            out.append("left ")
        elif all(p[1] > o[1] for o in others):
            out.append("right ")
        else:
            out.append("middle ")
    return out


@register_task("assembling-kits-seq-seen-colors", variant="seen")
@register_task("assembling-kits-seq-unseen-colors", variant="unseen")
class AssemblingKitsSeq(Task):
    """Put each of five coloured shapes into its matching hole of a kit, in the instructed order.

    **Randomisations:** kit position and yaw; five shapes drawn with replacement from the split's
    shape set (seen shapes in train, held-out shapes in val / test, as in CLIPort); each hole's yaw;
    five distinct colours (the variant's goal colours; unseen val / test draw from CLIPort's
    evaluation palette, the unseen colours plus blue, red and green); shape positions and yaws on
    the table; the order of the steps. Draws in which two holes of the same shape would get the same
    spatial word are redrawn, so every instruction names exactly one hole.

    **Instruction** (step style, CLIPort's template): "put the {color} {shape} in the
    {top / bottom / left / right / middle }{shape} hole" (the word only when the shape repeats);
    "done assembling kit." when complete.

    **Success:** each shape within 1.5 cm and 15 degrees (modulo its symmetry) of its hole, resting
    on the kit, in the instructed order; reward = leading steps done / 5 (each adds 1/5, as in
    Ravens). ``max_steps`` = 7.
    """

    max_steps = N_OBJECTS + 2
    lang_style = "step"

    def _load_objects(self, rng, options):
        layout = Layout()
        kxy, kyaw = layout.place_rect(rng, BOARD_HALF[:2], lambda r: np.pi / 2 + r.uniform(-np.pi / 4, np.pi / 4) + np.pi * r.randint(2),
                                      margin=0.0)
        self.kit_pose = Pose([kxy[0], kxy[1], 0.0], yaw_quat(kyaw))
        holes = [kxy + rot2(kyaw) @ h for h in HOLES]
        for _ in range(100):
            names = rng.choice(shape_set(self.split), N_OBJECTS).tolist()
            words = spatial_descriptors(np.array(holes), names)
            if all(w == "" or sum(1 for v, m in zip(words, names) if m == n and v == w) == 1 for w, n in zip(words, names)):
                break
        colors = rng.choice(color_pool(self.variant, self.split, N_OBJECTS), N_OBJECTS, replace=False).tolist()
        self.specs = [make_shape(n, SHAPE_HEIGHT) for n in names]
        hole_yaws = [float(rng.uniform(-np.pi, np.pi)) for _ in range(N_OBJECTS)]
        footprints = []
        for spec, h, y in zip(self.specs, HOLES, hole_yaws):
            m = spec.mesh(scale=HOLE_SCALE, height=0.0006, z0=BOARD_TOP)
            t = np.eye(4)
            t[:3, :3] = Pose([0, 0, 0], yaw_quat(y - kyaw)).rotation
            t[:2, 3] = h
            footprints.append((m.apply_transform(t), HOLE_COLOR))
        board = [((0, 0, BOARD_HALF[2]), BOARD_HALF, BOARD_COLOR)]
        self.kit = build_board(self.scene, board, "kit", self.kit_pose, footprints=footprints)
        self.holes, self.hole_yaws = holes, hole_yaws
        self.objects = []
        filled = [(h, s.radius) for h, s in zip(holes, self.specs)]  # where the shapes will go
        for i, (spec, c) in enumerate(zip(self.specs, colors)):
            xy, yaw = layout.place_object(rng, spec.radius, spec.grasp, margin=0.02, obstacles=filled)
            self.objects.append(build_shape(self.scene, spec, rgba(c), f"shape{i}", Pose([xy[0], xy[1], 0.0], yaw_quat(yaw))))
        self.order = rng.permutation(N_OBJECTS).tolist()
        self.names, self.colors, self.words = names, colors, words
        self.lang_goals = [f"put the {colors[i]} {names[i]} in the {words[i]}{names[i]} hole" for i in self.order]
        self.episode = {"shapes": names, "colors": colors, "order": self.order, "kit_xy": np.round(kxy, 4).tolist(),
                        "kit_yaw": round(kyaw, 4), "hole_words": [w.strip() for w in words]}

    # ---- state ------------------------------------------------------------------------------------------
    def _in_hole(self, i: int) -> bool:
        p = actor_pose(self.objects[i])
        d = np.linalg.norm(p.position[:2] - self.holes[i])
        flat = abs(p.euler[0]) < 0.2 and abs(p.euler[1]) < 0.2
        return bool(d < POS_TOL and flat and p.position[2] < BOARD_TOP + 0.005
                    and yaw_error(p.euler[2], self.hole_yaws[i], self.specs[i].symmetry) < YAW_TOL)

    def progress(self) -> int:
        for k, i in enumerate(self.order):
            if not self._in_hole(i):
                return k
        return N_OBJECTS

    def instruction(self) -> str:
        k = self.progress()
        return self.lang_goals[k] if k < N_OBJECTS else "done assembling kit."

    def reward(self) -> float:
        return self.progress() / N_OBJECTS

    def oracle(self) -> KeypointSequence | None:
        k = self.progress()
        if k == N_OBJECTS:
            return None
        i = self.order[k]
        spec, pose = self.specs[i], actor_pose(self.objects[i])
        yaw, g = pose.euler[2], spec.grasp
        grasp_xy = pose.position[:2] + rot2(yaw) @ g.xy
        others = [(actor_pose(o).position, s.radius) for j, (o, s) in enumerate(zip(self.objects, self.specs)) if j != i]
        if spec.symmetry > 0:
            n = int(round(2 * np.pi / spec.symmetry))
            turns = [float(wrap_angle(self.hole_yaws[i] - yaw + j * spec.symmetry)) for j in range(n)]
        else:
            turns = [0.0]
        pairs = [(yaw + g.yaw, yaw + g.yaw + d) for d in turns]

        def place_xy(pick_yaw, place_yaw):
            return self.holes[i] + rot2(yaw + place_yaw - pick_yaw) @ g.xy

        def place_clearance(pick_yaw, place_yaw):
            return finger_clearance(place_xy(pick_yaw, place_yaw), place_yaw, others)

        pick_yaw, place_yaw = choose_grasp(grasp_xy, pairs, others, place_clearance=place_clearance)
        pick = np.array([*grasp_xy, pose.position[2] + SHAPE_HEIGHT - GRASP_BELOW_TOP])
        place = np.array([*place_xy(pick_yaw, place_yaw), BOARD_TOP + SHAPE_HEIGHT - GRASP_BELOW_TOP + PLACE_DROP])
        return pick_place(pick, place, pick_yaw=pick_yaw, place_yaw=place_yaw)
