"""The 3D scene of a run: the robot's visual geometry from its Drake model, the body poses of each logged
tick (forward kinematics), the part while it is carried and the fixture it goes into.

Geometry comes from the illustration role of a SceneGraph the model is parsed into: boxes, cylinders,
spheres, ellipsoids and capsules become Rerun primitives; meshes Rerun reads (STL, OBJ, glTF/GLB) become
``Asset3D``; a mesh in another format (the UR5's COLLADA ``.dae`` visuals) falls back to a readable file of
the same stem beside it or in a sibling ``collision/`` folder, else it is skipped (one warning per robot).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
from pydrake.geometry import Box, Capsule, Convex, Cylinder, Ellipsoid, Mesh, Role, Sphere
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from csm_pipeline.robots import Robot, add_robot_model
from csm_pipeline.tasks import Part

MESH_SUFFIXES = (".stl", ".obj", ".glb", ".gltf")
DEFAULT_RGBA = (0.7, 0.7, 0.72, 1.0)
PART_RGBA = (0.35, 0.55, 0.85, 1.0)
FIXTURE_RGBA = (0.6, 0.45, 0.3, 1.0)
HOLE_CLEARANCE_M = 0.5e-3
FIXTURE_WALL_M = 0.025
FIXTURE_FLOOR_M = 0.01


@dataclass(frozen=True)
class Visual:
    """One visual geometry G of a body B: its pose X_BG (3x4), a Rerun archetype, a scale for meshes."""

    body: str
    X_BG: np.ndarray
    archetype: object
    scale: np.ndarray | None = None


class RobotScene:
    """The robot's model parsed with a SceneGraph: visuals per body, and batch forward kinematics."""

    def __init__(self, robot: Robot, warn: Callable[[str], None]):
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        self._instance = add_robot_model(plant, robot.description)
        plant.Finalize()
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._default_tool = robot.spec.tool_frame
        self.visuals, skipped = _visuals(plant, scene_graph.model_inspector())
        if skipped:
            warn(
                f"{robot.spec.name}: {len(skipped)} visual mesh(es) left out of the recording (no STL/OBJ/glTF "
                f"version found): {', '.join(sorted(set(skipped)))}"
            )
        with_geometry = {v.body for v in self.visuals}
        welded = {b.index() for b in plant.GetBodiesWeldedTo(plant.world_body())}
        bodies = [
            plant.get_body(i) for i in plant.GetBodyIndices(self._instance) if plant.get_body(i).name() in with_geometry
        ]
        self.moving = [b for b in bodies if b.index() not in welded]
        self.fixed = [b for b in bodies if b.index() in welded]
        self._chain = _checked_chain(plant, self._context)

    def fixed_poses(self) -> dict[str, np.ndarray]:
        """Poses X_WB (3x4) of the bodies welded to the world."""
        return {b.name(): self._plant.EvalBodyPoseInWorld(self._context, b).GetAsMatrix34() for b in self.fixed}

    def poses(self, q: np.ndarray, tool_frame: str | None = None) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """For rows q (K, n): X_WB (K, 3, 4) per moving body, and X_WF (K, 3, 4) of the tool frame F
        (``tool_frame``; None = the robot's)."""
        tool = self._plant.GetFrameByName(tool_frame or self._default_tool, self._instance)
        wanted = [b.index() for b in self.moving] + [tool.body().index()]
        X = self._chain.poses(q) if self._chain is not None else self._drake_poses(q, wanted)
        X_WF = compose(X[tool.body().index()], tool.GetFixedPoseInBodyFrame().GetAsMatrix34())
        return {b.name(): X[b.index()] for b in self.moving}, X_WF

    def _drake_poses(self, q: np.ndarray, wanted: list) -> dict:
        bodies = [self._plant.get_body(i) for i in dict.fromkeys(wanted)]
        out = np.empty((q.shape[0], len(bodies), 3, 4))
        set_positions, pose, context = self._plant.SetPositions, self._plant.EvalBodyPoseInWorld, self._context
        for k in range(q.shape[0]):
            set_positions(context, q[k])
            out[k] = [pose(context, body).GetAsMatrix34() for body in bodies]
        return {b.index(): out[:, i] for i, b in enumerate(bodies)}


class KinematicChain:
    """Forward kinematics of a tree of revolute, prismatic and weld joints, vectorised over many q:
    X_WB = X_WP · X_PF · X_FM(q) · X_MB for each body B with inboard joint frames F (on the parent P) and M
    (on B), using the joint data of the Drake plant."""

    def __init__(self, plant):
        by_child = {}
        for index in plant.GetJointIndices():
            joint = plant.get_joint(index)
            if joint.type_name() not in ("revolute", "prismatic", "weld"):
                raise ValueError(f"joint type {joint.type_name()}")
            by_child[joint.child_body().index()] = joint
        world = plant.world_body().index()
        self._world = world
        self._order = []
        placed = {world}
        pending = dict(by_child)
        while pending:
            ready = [child for child, joint in pending.items() if joint.parent_body().index() in placed]
            if not ready:
                raise ValueError("not a tree")
            for child in ready:
                joint = pending.pop(child)
                X_PF = joint.frame_on_parent().GetFixedPoseInBodyFrame().GetAsMatrix34()
                X_MB = joint.frame_on_child().GetFixedPoseInBodyFrame().inverse().GetAsMatrix34()
                if joint.type_name() == "weld":
                    X_PF = compose(X_PF, joint.X_FM().GetAsMatrix34())
                    axis, kind, start = None, "weld", -1
                elif joint.type_name() == "revolute":
                    axis, kind, start = np.asarray(joint.revolute_axis(), float), "revolute", joint.position_start()
                else:
                    axis, kind, start = np.asarray(joint.translation_axis(), float), "prismatic", joint.position_start()
                self._order.append((child, joint.parent_body().index(), X_PF, X_MB, kind, axis, start))
                placed.add(child)

    def poses(self, q: np.ndarray) -> dict:
        """X_WB (K, 3, 4) per body index, for rows q (K, n) of the plant's positions."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        K = q.shape[0]
        identity = np.broadcast_to(translation(np.zeros(3)), (K, 3, 4))
        X = {self._world: identity}
        for child, parent, X_PF, X_MB, kind, axis, start in self._order:
            X_WF = compose(X[parent], X_PF)
            if kind == "revolute":
                X_WF = compose(X_WF, _rotations(axis, q[:, start]))
            elif kind == "prismatic":
                X_FM = np.broadcast_to(translation(np.zeros(3)), (K, 3, 4)).copy()
                X_FM[:, :, 3] = q[:, start, None] * axis
                X_WF = compose(X_WF, X_FM)
            X[child] = compose(X_WF, X_MB)
        return X


def _rotations(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Poses (K, 3, 4) rotating by ``angle`` about the unit ``axis`` (Rodrigues)."""
    a = axis / np.linalg.norm(axis)
    A = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    out = np.zeros((angle.shape[0], 3, 4))
    out[:, :, :3] = np.eye(3) + s * A + (1.0 - c) * (A @ A)
    return out


def _checked_chain(plant, context) -> KinematicChain | None:
    """The vectorised chain if it agrees with Drake at a few random positions, else None (use Drake)."""
    try:
        chain = KinematicChain(plant)
    except ValueError:
        return None
    rng = np.random.default_rng(0)
    lower = np.nan_to_num(plant.GetPositionLowerLimits(), neginf=-np.pi).clip(-np.pi, None)
    upper = np.nan_to_num(plant.GetPositionUpperLimits(), posinf=np.pi).clip(None, np.pi)
    samples = rng.uniform(lower, upper, size=(3, plant.num_positions()))
    ours = chain.poses(samples)
    for k, q in enumerate(samples):
        plant.SetPositions(context, q)
        for body_index, X in ours.items():
            if body_index == plant.world_body().index():
                continue
            drake = plant.EvalBodyPoseInWorld(context, plant.get_body(body_index)).GetAsMatrix34()
            if not np.allclose(X[k], drake, atol=1e-9):
                return None
    return chain


def _rgba(inspector, geometry_id) -> tuple[float, float, float, float]:
    properties = inspector.GetIllustrationProperties(geometry_id)
    if properties is not None and properties.HasProperty("phong", "diffuse"):
        return tuple(float(c) for c in properties.GetProperty("phong", "diffuse").rgba)
    return DEFAULT_RGBA


def _color(rgba) -> list[int]:
    return [int(round(255 * np.clip(c, 0.0, 1.0))) for c in rgba]


def _mesh_file(path: Path) -> Path | None:
    """The file itself if Rerun reads it, else a same-stem readable file beside it or in ../collision/."""
    if path.suffix.lower() in MESH_SUFFIXES:
        return path if path.is_file() else None
    for folder in (path.parent, path.parent.parent / "collision"):
        for suffix in MESH_SUFFIXES:
            for candidate in (folder / (path.stem + suffix), folder / (path.stem + suffix.upper())):
                if candidate.is_file():
                    return candidate
    return None


def _visuals(plant, inspector) -> tuple[list[Visual], list[str]]:
    visuals: list[Visual] = []
    skipped: list[str] = []
    for geometry_id in inspector.GetAllGeometryIds(Role.kIllustration):
        body = plant.GetBodyFromFrameId(inspector.GetFrameId(geometry_id))
        if body is None:
            continue
        shape = inspector.GetShape(geometry_id)
        color = _color(_rgba(inspector, geometry_id))
        X_BG = inspector.GetPoseInFrame(geometry_id).GetAsMatrix34()
        scale = None
        if isinstance(shape, Box):
            archetype = rr.Boxes3D(half_sizes=[0.5 * shape.size()], colors=[color], fill_mode="solid")
        elif isinstance(shape, Cylinder):
            archetype = rr.Cylinders3D(
                lengths=[shape.length()], radii=[shape.radius()], colors=[color], fill_mode="solid"
            )
        elif isinstance(shape, Sphere):
            archetype = rr.Ellipsoids3D(half_sizes=[[shape.radius()] * 3], colors=[color], fill_mode="solid")
        elif isinstance(shape, Ellipsoid):
            archetype = rr.Ellipsoids3D(
                half_sizes=[[shape.a(), shape.b(), shape.c()]], colors=[color], fill_mode="solid"
            )
        elif isinstance(shape, Capsule):
            archetype = rr.Capsules3D(
                lengths=[shape.length()],
                radii=[shape.radius()],
                translations=[[0.0, 0.0, -0.5 * shape.length()]],
                colors=[color],
                fill_mode="solid",
            )
        elif isinstance(shape, Mesh | Convex):
            source = shape.source()
            path = _mesh_file(Path(source.path())) if source.is_path() else None
            if path is None:
                skipped.append(Path(source.path()).name if source.is_path() else source.description())
                continue
            archetype = rr.Asset3D(path=path, albedo_factor=color)
            scale = np.asarray(shape.scale3(), dtype=float)
        else:  # half spaces and other unbounded shapes: nothing to draw
            continue
        visuals.append(Visual(body.name(), X_BG, archetype, scale))
    return visuals, skipped


# --- the part and the fixture -----------------------------------------------------------------------


@dataclass(frozen=True)
class PartShape:
    """The part as a solid: a cylinder along its z axis (``radius``, ``length``) or a box (``half_sizes``)."""

    radius: float | None
    length: float
    half_sizes: np.ndarray

    def archetype(self, rgba=PART_RGBA):
        if self.radius is not None:
            return rr.Cylinders3D(lengths=[self.length], radii=[self.radius], colors=[_color(rgba)], fill_mode="solid")
        return rr.Boxes3D(half_sizes=[self.half_sizes], colors=[_color(rgba)], fill_mode="solid")


def part_shape(part: Part) -> PartShape:
    """The uniform solid of the part's mass with its principal moments (inertia products ignored): a cylinder
    along z when Ixx = Iyy (the shipped peg: r = 15 mm, L = 120 mm), else a box."""
    m = part.mass_kg
    ixx, iyy, izz = part.inertia_kgm2[:3]
    if m > 0 and np.isclose(ixx, iyy, rtol=1e-3):
        r2 = 2.0 * izz / m
        l2 = 12.0 * ixx / m - 3.0 * r2
        if r2 > 0 and l2 > 0:
            r, length = float(np.sqrt(r2)), float(np.sqrt(l2))
            return PartShape(r, length, np.array([r, r, length / 2]))
    # Box a x b x c: Ixx = m (b^2 + c^2) / 12 ...
    squares = 6.0 / max(m, 1e-9) * np.array([iyy + izz - ixx, ixx + izz - iyy, ixx + iyy - izz])
    half = 0.5 * np.sqrt(np.clip(squares, 1e-6, None))
    return PartShape(None, float(2 * half[2]), half)


def fixture_boxes(shape: PartShape, depth_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Centres and half sizes of boxes forming a block with a hole for the part, in the frame of the part at
    its final (inserted) pose with z pointing into the hole: the part's bottom face is at z = L/2, the block's
    top at z = L/2 - depth_m, its floor under the part."""
    hx, hy = shape.half_sizes[0] + HOLE_CLEARANCE_M, shape.half_sizes[1] + HOLE_CLEARANCE_M
    wall = FIXTURE_WALL_M
    top, bottom = shape.length / 2 - depth_m, shape.length / 2 + HOLE_CLEARANCE_M
    zc, hz = (top + bottom) / 2, max((bottom - top) / 2, 1e-4)
    centers = [
        [hx + wall / 2, 0.0, zc],
        [-hx - wall / 2, 0.0, zc],
        [0.0, hy + wall / 2, zc],
        [0.0, -hy - wall / 2, zc],
        [0.0, 0.0, bottom + FIXTURE_FLOOR_M / 2],
    ]
    half_sizes = [
        [wall / 2, hy + wall, hz],
        [wall / 2, hy + wall, hz],
        [hx, wall / 2, hz],
        [hx, wall / 2, hz],
        [hx + wall, hy + wall, FIXTURE_FLOOR_M / 2],
    ]
    return np.array(centers), np.array(half_sizes)


# --- rotations ------------------------------------------------------------------------------------------


def quaternions_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of rotation matrices R (..., 3, 3), w >= 0 (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    m00, m11, m22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    trace = m00 + m11 + m22
    candidates = np.stack([trace, m00, m11, m22], axis=1)
    which = np.argmax(candidates, axis=1)
    q = np.empty((R.shape[0], 4))
    for case in range(4):
        rows = which == case
        if not np.any(rows):
            continue
        r = R[rows]
        if case == 0:
            s = 2.0 * np.sqrt(1.0 + trace[rows])
            q[rows] = np.stack(
                [(r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s, (r[:, 1, 0] - r[:, 0, 1]) / s, 0.25 * s],
                axis=1,
            )
        elif case == 1:
            s = 2.0 * np.sqrt(1.0 + r[:, 0, 0] - r[:, 1, 1] - r[:, 2, 2])
            q[rows] = np.stack(
                [0.25 * s, (r[:, 0, 1] + r[:, 1, 0]) / s, (r[:, 0, 2] + r[:, 2, 0]) / s, (r[:, 2, 1] - r[:, 1, 2]) / s],
                axis=1,
            )
        elif case == 2:
            s = 2.0 * np.sqrt(1.0 + r[:, 1, 1] - r[:, 0, 0] - r[:, 2, 2])
            q[rows] = np.stack(
                [(r[:, 0, 1] + r[:, 1, 0]) / s, 0.25 * s, (r[:, 1, 2] + r[:, 2, 1]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s],
                axis=1,
            )
        else:
            s = 2.0 * np.sqrt(1.0 + r[:, 2, 2] - r[:, 0, 0] - r[:, 1, 1])
            q[rows] = np.stack(
                [(r[:, 0, 2] + r[:, 2, 0]) / s, (r[:, 1, 2] + r[:, 2, 1]) / s, 0.25 * s, (r[:, 1, 0] - r[:, 0, 1]) / s],
                axis=1,
            )
    q *= np.where(q[:, 3:4] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(*shape, 4)


def compose(X_AB: np.ndarray, X_BC: np.ndarray) -> np.ndarray:
    """X_AC for 3x4 poses (broadcasting over leading axes)."""
    if X_BC.ndim == 2 and X_AB.ndim == 3:  # many poses times one: a single (3K x 3) @ (3 x 4) product
        out = (X_AB[:, :, :3].reshape(-1, 3) @ X_BC).reshape(X_AB.shape)
        out[:, :, 3] += X_AB[:, :, 3]
        return out
    R = X_AB[..., :3, :3] @ X_BC[..., :3, :3]
    p = (X_AB[..., :3, :3] @ X_BC[..., :3, 3:4])[..., 0] + X_AB[..., :3, 3]
    return np.concatenate([R, p[..., None]], axis=-1)


def translation(p: np.ndarray) -> np.ndarray:
    X = np.zeros((3, 4))
    X[:, :3] = np.eye(3)
    X[:, 3] = p
    return X
