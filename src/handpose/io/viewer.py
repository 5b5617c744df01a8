"""The 3-D scene of a solution (meshcat), its self-contained HTML page and a live view.

The scene is built from a :class:`~handpose.pipeline.Solution` (nothing is solved again):
the object at its posture (semi-transparent), the hand at its IK configuration, the
contacts, the contact forces (one length scale for all arrows), the weight at the COM, the
COM and contact-centroid markers, the vertical line through the COM that shows the paper's
result at a glance, and each contact's friction cone when the friction model was used.
World frame: gravity along -Z, the COM at the origin.

The HTML page is written without a server: a recording meshcat "window" keeps the scene
commands (as meshcat's own server would) and the page inlines meshcat's viewer script and
each command as a ``data:`` URL, so it opens from ``file://`` with the network off.
"""

from __future__ import annotations

import base64
import html
import json
import time
from dataclasses import dataclass
from importlib.resources import files
from typing import Any

import numpy as np

from handpose._io import write_atomic
from handpose.io.types import PlanLike, SolutionLike
from handpose.tolerances import tol

COLORS = {
    "object": 0x8FB8DE,
    "hand": 0xD8D8D8,
    "contact": 0xE4572E,
    "force": 0xE4572E,
    "weight": 0x222222,
    "com": 0x222222,
    "centroid": 0x2E86AB,
    "vertical": 0x2E86AB,
    "cone": 0xF3A712,
}


@dataclass(frozen=True)
class SceneInfo:
    """What the scene shows, for legends and summaries.

    Attributes:
        force_scale: arrow length per newton [m/N], the same for every arrow.
        size: the object's size [m] the markers are scaled to.
        target: (3,) the point the camera looks at, world frame [m]: the centre of the
            object and the fingertips.
        radius: radius of the sphere around ``target`` holding the object and fingertips [m].
        camera: (3,) camera position, world frame [m].
        paths: the scene paths set, e.g. ``meshcat/object``, ``meshcat/hand/link_1.0_0``.
        animations: the checked cases whose simulated motion the page can play.
    """

    force_scale: float
    size: float
    target: np.ndarray
    radius: float
    camera: np.ndarray
    paths: tuple[str, ...]
    animations: tuple[str, ...] = ()


class RecordingWindow:
    """A meshcat window that records the scene instead of sending it to a server.

    It keeps, per path, the last object, transform and properties, like meshcat's own
    zmq server, and writes them into a static page.
    """

    def __init__(self) -> None:
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()
        self.order: list[str] = []
        self.animations: list[bytes] = []

    def send(self, command: Any) -> None:
        """Record one meshcat command (SetObject, SetTransform, SetProperty, Delete, SetAnimation)."""
        import umsgpack
        from meshcat.servers.tree import find_node

        data = command.lower()
        packed = umsgpack.packb(data)
        path = [p for p in data["path"].split("/") if p]
        node = find_node(self.tree, path)
        kind = data["type"]
        if kind == "set_object":
            node.object = packed
            node.properties = []
            self.order.append("/".join(path))
        elif kind == "set_transform":
            node.transform = packed
        elif kind == "set_property":
            node.properties.append(packed)
        elif kind == "delete" and path:
            parent = find_node(self.tree, path[:-1])
            parent.pop(path[-1], None)
        elif kind == "set_animation":  # not part of the scene: the page plays it on request
            self.animations.append(packed)

    def commands(self) -> list[bytes]:
        """The recorded commands, in the order meshcat's server would replay them."""
        from meshcat.servers.tree import walk

        out: list[bytes] = []
        for node in walk(self.tree):
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
        return out


PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
  body {{ margin: 0; }}
  #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
  #legend {{ position: absolute; left: 12px; top: 10px; max-width: 46em; padding: 8px 12px;
             font: 13px/1.45 sans-serif; color: #111; background: rgba(255,255,255,0.82);
             border-radius: 6px; }}
  #legend b {{ font-size: 14px; }}
  .sw {{ display: inline-block; width: 10px; height: 10px; border-radius: 2px;
         margin: 0 4px 0 10px; vertical-align: baseline; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="legend">{legend}</div>
<script>
{viewer_js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
window.handposeCommands = {count};
window.handposeApplied = 0;
window.handposeErrors = [];
var handposeScene = {commands};
handposeScene.reduce(function (chain, uri) {{
  return chain.then(function () {{ return fetch(uri); }})
    .then(function (res) {{ return res.arrayBuffer(); }})
    .then(function (buffer) {{
      viewer.handle_command_bytearray(new Uint8Array(buffer));
      window.handposeApplied += 1;
    }})
    .catch(function (err) {{ window.handposeErrors.push(String(err)); }});
}}, Promise.resolve()).then(function () {{
  var first = Object.keys(handposeAnimations)[0];
  if (first !== undefined) {{ handposeAnimate(first); }}
}});
var handposeAnimations = {animations};
function handposeAnimate(name) {{
  return fetch(handposeAnimations[name])
    .then(function (res) {{ return res.arrayBuffer(); }})
    .then(function (buffer) {{ viewer.handle_command_bytearray(new Uint8Array(buffer)); }})
    .catch(function (err) {{ window.handposeErrors.push(String(err)); }});
}}
</script>
</body>
</html>
"""


HAND_OPACITY = 0.45  # the hand must not hide the object, the arrows and the cones
ANIMATION_PERIOD = 0.04  # [s] between the frames of a simulated motion
CAMERA_DIRECTION = np.array([1.2, -1.7, 1.0])  # front-right, above
CAMERA_DISTANCE = 2.6  # [framed radii]


def _swatch(color: int, text: str) -> str:
    return f'<span class="sw" style="background:#{color:06x}"></span>{html.escape(text)}'


def _legend(sol: SolutionLike, info: SceneInfo, prefix: tuple[str, ...] = ()) -> str:
    post = sol.posture
    lines = [f"<b>{html.escape(sol.scene.title or sol.object.name)}</b>"]
    model = "Coulomb friction" if post.friction is not None else "push or pull (Ito et al. 2009)"
    if post.feasible and post.cost is not None:
        lines.append(
            f"{post.mode} posture, {model}: V = {post.cost:.4g} N&sup2;"
            + (f" (paper: {post.friction.frictionless_cost:.4g} N&sup2;)" if post.friction else "")
        )
    else:
        lines.append(f"{model}: no feasible posture")
    lines.append(
        f"gravity along &minus;Z; forces: 1 N = {info.force_scale * 1000:.3g} mm; "
        f"weight {sol.object.mass * post.gravity:.3g} N"
    )
    keys = [
        _swatch(COLORS["force"], "contact forces"),
        _swatch(COLORS["weight"], "weight at the COM"),
        _swatch(COLORS["centroid"], "contact centroid / vertical through the COM"),
    ]
    if post.friction is not None:
        keys.append(_swatch(COLORS["cone"], "friction cones"))
    if sol.hand is not None:
        keys.append(_swatch(COLORS["hand"], f"{sol.hand.name}" + ("" if sol.hand.holds else " (not valid)")))
    lines.append(" ".join(keys))
    toggles = [("hand", "hand")] if sol.hand is not None else []
    toggles += [("forces", "forces"), ("weight", "weight")]
    if post.friction is not None:
        toggles.append(("cones", "cones"))
    if sol.check is not None:
        options = " ".join(
            f'<option value="{html.escape(c.name)}">{html.escape(c.name)}: '
            f"{'held' if c.held else 'FAILED'}</option>"
            for c in sol.check.cases
        )
        verdict = f"{sum(c.held for c in sol.check.cases)} of {len(sol.check.cases)} cases hold"
        lines.append(
            f"MuJoCo check: {verdict}; play "
            f'<select id="handpose-case" onchange="handposeAnimate(this.value)">{options}</select>'
        )
    lines.append(
        "show: "
        + " ".join(
            f'<label><input type="checkbox" checked data-path="{path}" onchange="viewer.set_property('
            f"{_js_path(*prefix, path)}, 'visible', this.checked)\">{text}</label>"
            for path, text in toggles
        )
    )
    return "<br>".join(lines)


def _material(color: int, opacity: float = 1.0) -> Any:
    from meshcat.geometry import MeshLambertMaterial

    return MeshLambertMaterial(color=color, opacity=opacity, transparent=opacity < 1.0)


def _mesh_geometry(vertices: np.ndarray, faces: np.ndarray) -> Any:
    from meshcat.geometry import TriangularMeshGeometry

    return TriangularMeshGeometry(np.asarray(vertices, dtype=np.float32), np.asarray(faces, dtype=np.uint32))


def _align_y(direction: np.ndarray) -> np.ndarray:
    """Rotation taking +Y (meshcat cylinders' axis) to a unit direction."""
    from handpose.core.grasp import rotation_between

    return rotation_between(np.array([0.0, 1.0, 0.0]), direction)


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def _arrow(vis: Any, tail: np.ndarray, vector: np.ndarray, radius: float, color: int) -> None:
    """A shaft and a head from tail along vector (both in the world frame).

    An arrow shorter than its own radius is not drawn (a force of ~0 N).
    """
    from meshcat.geometry import Cylinder, Mesh

    length = float(np.linalg.norm(vector))
    if length < radius:
        return
    d = vector / length
    head = min(length * 0.35, 6 * radius)
    R = _align_y(d)
    shaft = max(length - head, 0.1 * radius)
    vis["shaft"].set_object(Mesh(Cylinder(shaft, radius), _material(color)))
    vis["shaft"].set_transform(_pose(R, tail + d * shaft / 2))
    vis["head"].set_object(Mesh(Cylinder(head, radiusTop=0.0, radiusBottom=2.2 * radius), _material(color)))
    vis["head"].set_transform(_pose(R, tail + d * (shaft + head / 2)))


def build_scene(vis: Any, sol: SolutionLike) -> SceneInfo:
    """Draw a solution into a meshcat Visualizer (a live one or a recording one).

    Returns:
        What was drawn, with the force scale and the camera position.
    """
    from meshcat.geometry import Cylinder, Mesh, Sphere

    obj, contacts, post = sol.object, sol.contacts, sol.posture
    size = obj.size
    To = sol.hand.object_pose if sol.hand is not None else post.object_pose
    if To is None:  # no posture holds: show the object as loaded, COM at the origin
        To = np.eye(4)
        To[:3, 3] = -np.asarray(obj.com)
    To = np.asarray(To)
    R, t = To[:3, :3], To[:3, 3]
    paths = []

    def put(name: str, geometry: Any, material: Any, pose: np.ndarray | None = None) -> None:
        node = vis[name]
        node.set_object(Mesh(geometry, material))
        if pose is not None:
            node.set_transform(pose)
        paths.append(f"meshcat/{name}")

    put("object", _mesh_geometry(obj.mesh.vertices, obj.mesh.faces), _material(COLORS["object"], 0.45), To)

    # the hand at its configuration: each visual mesh, placed by forward kinematics
    if sol.hand is not None:
        import pinocchio as pin

        hand = sol.hand.model
        data = hand.model.createData()
        pin.forwardKinematics(hand.model, data, np.asarray(sol.hand.q))
        for g in hand.geometry:
            mesh = _mesh_geometry(g.mesh.vertices, g.mesh.faces)
            put(f"hand/{g.name}", mesh, _material(COLORS["hand"], HAND_OPACITY), g.pose(data))

    # contacts and forces (world frame); arrows end at the contact they act on
    p_world = np.asarray(contacts.positions) @ R.T + t
    marker = 0.035 * size
    forces = np.asarray(post.forces) @ R.T if post.forces is not None else np.zeros((len(contacts), 3))
    weight = obj.mass * post.gravity
    largest = max(float(np.linalg.norm(forces, axis=1).max(initial=0.0)), weight)
    scale = 0.6 * size / largest  # [m/N]
    for k, p in enumerate(p_world):
        put(f"contacts/{k}", Sphere(marker * 0.6), _material(COLORS["contact"]), _pose(np.eye(3), p))
        if post.forces is not None:
            v = forces[k] * scale
            _arrow(vis[f"forces/{k}"], p - v, v, 0.012 * size, COLORS["force"])
            paths.append(f"meshcat/forces/{k}")
    # the weight at the COM (the world origin), the COM, the centroid, the vertical line
    _arrow(vis["weight"], np.zeros(3), np.array([0.0, 0.0, -weight * scale]), 0.014 * size, COLORS["weight"])
    paths.append("meshcat/weight")
    put("com", Sphere(marker * 0.7), _material(COLORS["com"]), _pose(np.eye(3), np.zeros(3)))
    centroid = np.asarray(contacts.centroid) @ R.T + t
    put("centroid", Sphere(marker * 0.7), _material(COLORS["centroid"]), _pose(np.eye(3), centroid))
    put(
        "vertical",
        Cylinder(2.4 * size, 0.004 * size),
        _material(COLORS["vertical"], 0.7),
        _pose(_align_y(np.array([0.0, 0.0, 1.0])), np.zeros(3)),
    )

    # friction cones: the forces a contact may apply, around its inward normal
    if post.friction is not None:
        n_world = np.asarray(contacts.normals) @ R.T
        height = 0.35 * size
        for k, (p, n) in enumerate(zip(p_world, n_world)):
            mu = float(post.friction.mu[k])
            if mu <= 0:
                continue
            radius = height * mu
            # apex at the contact, opening into the object along -n
            cone = Cylinder(height, radiusTop=0.0, radiusBottom=radius)
            pose = _pose(_align_y(n), p - n * height / 2)
            put(f"cones/{k}", cone, _material(COLORS["cone"], 0.35), pose)

    # the camera frames the object and the fingertips: meshcat's camera looks at the
    # origin, so the scene is shifted by minus their centre; the camera's frame is Y-up:
    # world (x, y, z) -> (x, z, -y)
    points = np.vstack([np.asarray(obj.hull.vertices) @ R.T + t, p_world])
    if sol.hand is not None and sol.hand.fingertips:
        points = np.vstack([points, p_world + sol.hand.tip_radius * (np.asarray(contacts.normals) @ R.T)])
    lo, hi = points.min(axis=0), points.max(axis=0)
    target = 0.5 * (lo + hi)
    radius = float(np.linalg.norm(points - target, axis=1).max())
    offset = CAMERA_DIRECTION / np.linalg.norm(CAMERA_DIRECTION) * CAMERA_DISTANCE * radius
    vis.set_transform(_pose(np.eye(3), -target))
    _camera(vis, offset)
    animations = _animate(vis, sol) if sol.check is not None else ()
    return SceneInfo(
        force_scale=scale,
        size=size,
        target=target,
        radius=radius,
        camera=target + offset,
        paths=tuple(paths),
        animations=animations,
    )


def _moves(poses: list[np.ndarray]) -> bool:
    """Whether a sequence of placements moves visibly (an entry by more than ``tol.view_still``)."""
    first = poses[0]
    return any(np.abs(T - first).max() > tol.view_still for T in poses)


def _animate(vis: Any, sol: SolutionLike) -> tuple[str, ...]:
    """Send each checked case's simulated motion as a meshcat animation; return their names.

    The object and the hand's links move as simulated; contacts, forces and cones stay
    where they were planned (a grasp that holds shows no visible motion).
    """
    import pinocchio as pin
    from meshcat.animation import Animation

    names: list[str] = []
    result = sol.hand
    hand = result.model if result is not None else None
    data = hand.model.createData() if hand is not None else None
    for case in sol.check.cases:
        traj = case.trajectory
        if traj is None:
            continue
        dt = float(traj.times[1] - traj.times[0]) if len(traj.times) > 1 else 0.0  # [s]
        step = max(1, round(ANIMATION_PERIOD / dt)) if dt > 0 else max(1, len(traj.times))
        frames = range(0, len(traj.times), step)
        tracks = {"object": [np.asarray(traj.object_poses[i]) for i in frames]}
        if hand is not None and result is not None:
            links: dict[str, list[np.ndarray]] = {f"hand/{g.name}": [] for g in hand.geometry}
            for i in frames:
                q = hand.set_joints(np.asarray(result.q), dict(zip(traj.joints, traj.angles[i])))
                pin.forwardKinematics(hand.model, data, q)
                for g in hand.geometry:
                    links[f"hand/{g.name}"].append(g.pose(data))
            # a link that does not move needs no track (the page stays small)
            tracks.update({k: v for k, v in links.items() if _moves(v)})
        anim = Animation(default_framerate=round(1.0 / ANIMATION_PERIOD))
        for k in range(len(frames)):
            with anim.at_frame(vis, k) as frame:
                for path, poses in tracks.items():
                    frame[path].set_transform(poses[k])
        vis.set_animation(anim, play=True, repetitions=1)
        names.append(case.name)
    return tuple(names)


def _camera(vis: Any, offset: np.ndarray) -> None:
    """Put meshcat's camera at ``offset`` from the origin it looks at; hide the axes and grid."""
    vis_root = _root(vis)
    vis_root["/Cameras/default/rotated/<object>"].set_property("position", [offset[0], offset[2], -offset[1]])
    vis_root["/Axes"].set_property("visible", False)  # the COM sits at the origin: no triad there
    vis_root["/Grid"].set_property("visible", False)  # nothing rests on a floor here


def _js_path(*parts: str) -> str:
    """A meshcat path as the JavaScript array the viewer's set_property takes."""
    return "[" + ", ".join(f"'{p}'" for p in ("meshcat", *parts)) + "]"


def _root(vis: Any) -> Any:
    """A view of the same window at the tree's root (for /Cameras, /Axes, /Grid)."""
    from meshcat.path import Path
    from meshcat.visualizer import Visualizer

    class _Root:
        def __getitem__(self, path: str) -> Any:
            return Visualizer.view_into(vis.window, Path(tuple(p for p in path.split("/") if p)))

    return _Root()


def scene_html(sol: SolutionLike) -> tuple[str, SceneInfo]:
    """The self-contained HTML page of a solution, and what it shows."""
    from meshcat.visualizer import Visualizer

    window = RecordingWindow()
    vis = Visualizer(window=window)
    info = build_scene(vis, sol)
    title = f"handpose: {sol.scene.title or sol.object.name}"
    return _page(window, title, _legend(sol, info), info.animations), info


def _page(window: RecordingWindow, title: str, legend: str, animation_names: tuple[str, ...]) -> str:
    """The page of a recorded scene: meshcat's viewer, the commands and animations inline."""
    commands = window.commands()
    uris = ",\n".join(_data_uri(c) for c in commands)
    viewer_js = (files("meshcat") / "viewer" / "dist" / "main.min.js").read_text(encoding="utf-8")
    viewer_js = viewer_js.replace("</script", "<\\/script")
    animations = ",\n".join(
        f"{json.dumps(name)}: {_data_uri(c)}" for name, c in zip(animation_names, window.animations)
    )
    return PAGE.format(
        title=html.escape(title),
        legend=legend,
        viewer_js=viewer_js,
        count=len(commands),
        commands="[\n" + uris + "\n]",
        animations="{\n" + animations + "\n}",
    )


def _data_uri(command: bytes) -> str:
    return '"data:application/octet-binary;base64,' + base64.b64encode(command).decode("ascii") + '"'


def plan_html(plan: PlanLike) -> str:
    """One self-contained page with a plan's grasps and a control to switch between them."""
    from meshcat.visualizer import Visualizer

    window = RecordingWindow()
    vis = Visualizer(window=window)
    legends: list[str] = []
    options: list[str] = []
    names: list[str] = []
    infos = []
    for rank, sol in enumerate(plan.grasps, 1):
        path = f"grasp{rank}"
        info = build_scene(vis[path], sol)
        infos.append(info)
        if rank > 1:
            vis[path].set_property("visible", False)
        style = "" if rank == 1 else ' style="display:none"'
        legends.append(f'<div class="grasp" id="legend-{path}"{style}>{_legend(sol, info, (path,))}</div>')
        hand = "" if sol.hand is None else (", hand ok" if sol.hand.holds else ", hand FAILS")
        options.append(f'<option value="{rank}">{rank}: V = {sol.posture.cost:.4g} N&sup2;{hand}</option>')
        names.extend(f"{rank} {a}" for a in info.animations)
    if infos:  # the camera framed on the best grasp
        first = infos[0]
        _camera(vis, first.camera - first.target)
    count = len(plan.grasps)
    switch = (
        f"<b>{html.escape(plan.scene.title or plan.object.name)}</b>: {count} best grasps; show "
        f'<select id="handpose-grasp" onchange="handposeShow(this.value, {count})">'
        f"{''.join(options)}</select>"
    )
    page = _page(
        window, f"handpose plan: {plan.scene.title or plan.object.name}", switch + "".join(legends), ()
    )
    script = """<script>
function handposeShow(rank, count) {
  for (var k = 1; k <= count; k++) {
    viewer.set_property(['meshcat', 'grasp' + k], 'visible', k == rank);
    document.getElementById('legend-grasp' + k).style.display = k == rank ? '' : 'none';
  }
}
</script>
</body>"""
    return page.replace("</body>", script, 1)


def export_plan_html(plan: PlanLike, path: str) -> None:
    """Write a plan's page to ``path`` atomically."""
    write_atomic(path, plan_html(plan))


def export_html(sol: SolutionLike, path: str) -> SceneInfo:
    """Write the solution's page to ``path`` atomically; return what it shows."""
    page, info = scene_html(sol)
    write_atomic(path, page)
    return info


def serve(sol: SolutionLike) -> None:
    """Show the solution in a live meshcat viewer on 127.0.0.1 until Ctrl-C (or SIGTERM).

    The signals only set a flag; the viewer's server is then stopped here, explicitly.
    """
    import contextlib
    import io
    import signal

    from meshcat.visualizer import Visualizer

    stop = []
    previous = {s: signal.signal(s, lambda *_: stop.append(True)) for s in (signal.SIGINT, signal.SIGTERM)}
    with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its own banner
        vis = Visualizer()
    try:
        info = build_scene(vis, sol)
        print(
            f"handpose view: {vis.url()}  (1 N = {info.force_scale * 1000:.3g} mm; Ctrl-C to stop)",
            flush=True,
        )
        while not stop:
            time.sleep(0.2)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        # close the request socket without lingering, then stop meshcat's server
        with contextlib.suppress(Exception):
            vis.window.zmq_socket.close(linger=0)
        proc = getattr(vis.window, "server_proc", None)
        if proc is not None:
            proc.kill()
            with contextlib.suppress(Exception):
                proc.wait(timeout=5)
    print("handpose view: stopped", flush=True)
