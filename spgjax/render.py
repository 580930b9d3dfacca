"""Rendering of episodes: frames through MuJoCo's offscreen renderer, videos (.mp4, .gif) and Brax's HTML viewer.

    renderer = Renderer(vec_env, width=480, height=360)     # vec_env: spgjax.envs.VecEnv (or its .env)
    images = [renderer.frame(state) for state in states]    # one unbatched brax State each -> uint8 [H, W, 3]
    renderer.close()
    write_video("episode.mp4", images, fps=video_fps(vec_env))

Brax envs are drawn from their generalized coordinates (``pipeline_state.q``; every brax 0.14.2 backend, spring,
positional, generalized and mjx, keeps the MuJoCo model as ``env.sys.mj_model``) with a camera tracking the
torso from the side. PointGoal is drawn from above with the robot from the model and, as decorative geoms, what
is not a body of its model: hazards (blue discs), the goal (green) and every vase of ``info["vases_qpos"]``
(teal boxes; the model's own vase bodies, a few slots that sleeping vases leave parked far away, are hidden).

The OpenGL backend. MuJoCo 4.0.1 reads ``MUJOCO_GL`` once, when ``mujoco`` is imported
(``mujoco/rendering/classic/gl_context.py`` runs at import and fixes ``mujoco.GLContext`` and with it what
``mujoco.Renderer`` uses); brax, and so ``spgjax.envs``, imports mujoco. Without ``MUJOCO_GL`` Linux gets GLFW,
which needs a display. This module does not use ``mujoco.Renderer``: it reads ``MUJOCO_GL`` when a ``Renderer`` is
created and makes the EGL or OSMesa context itself (``mujoco.egl`` / ``mujoco.osmesa``, which also fix PyOpenGL's
platform on their first import), so ``select_gl_backend()`` works whenever it runs before the first render, also
after mujoco was imported; it is called when this module is imported. What does hold at import time: code that
uses ``mujoco.Renderer`` itself needs ``MUJOCO_GL`` set before anything imports mujoco, and one process can use only
one of EGL and OSMesa (PyOpenGL's platform is fixed by the first).

A failed ``mjr_makeContext`` poisons the process in mujoco 4.0.1: the next ``MjrContext`` aborts it
(``libc++abi: __cxa_guard_acquire detected recursive initialization``, seen after a GLFW attempt without a display),
so ``check_renderer`` tries its render in a subprocess, and ``Renderer`` creates the MuJoCo context only once an
OpenGL context exists.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
import warnings
from typing import Iterable, Sequence

import numpy as np

__all__ = ["Renderer", "brax_html", "check_renderer", "control_dt", "frames", "select_gl_backend", "video_fps",
           "write_video"]

VIDEO_SUFFIXES = (".mp4", ".gif")
_INSTALL_HINT = ("install an EGL driver (Debian: libegl1 libgl1-mesa-dri) or OSMesa (libosmesa6) and set "
                 "MUJOCO_GL=egl or osmesa")
_MP4_HINT = "writing .mp4 needs imageio and imageio-ffmpeg: pip install 'spgjax[video]'"

# Safety-Gymnasium's colours (safety_gymnasium/assets/color.py): goal green, hazards blue, vases aqua. The goal and
# hazards are translucent there too; here a little less, so that they read from above in a small video.
GOAL_RGBA = (0.0, 1.0, 0.0, 0.5)
HAZARD_RGBA = (0.0, 0.0, 1.0, 0.5)
VASE_RGBA = (0.0, 1.0, 1.0, 1.0)
ROBOT_RGBA = (0.85, 0.25, 0.2, 1.0)
FLOOR_RGBA = (0.82, 0.82, 0.85, 1.0)
_HIDDEN_GROUP = 5  # the model's vase slots go to a geom group the scene options switch off


def select_gl_backend() -> str:
    """Pick an offscreen OpenGL backend where none is chosen: ``MUJOCO_GL=egl`` on Linux without a display.

    Leaves a set ``MUJOCO_GL`` alone (an empty one counts as unset), follows ``PYOPENGL_PLATFORM`` when that is
    egl or osmesa (PyOpenGL can load only that one), and changes nothing where ``DISPLAY`` or ``WAYLAND_DISPLAY``
    is set or on macOS and Windows (whose own backends need no display). Returns the ``MUJOCO_GL`` in force ("" for
    MuJoCo's default). Renderers created after this call use it; ``mujoco.Renderer`` only if mujoco is imported
    after it (see the module docstring).
    """
    if not os.environ.get("MUJOCO_GL", "").strip() and platform.system() == "Linux" \
            and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        pyopengl = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
        os.environ["MUJOCO_GL"] = pyopengl if pyopengl in ("egl", "osmesa") else "egl"
    return os.environ.get("MUJOCO_GL", "").strip().lower()


select_gl_backend()


def _gl_context(width: int, height: int):
    """An OpenGL context for ``MUJOCO_GL`` as it is now (egl, osmesa, or mujoco's own choice otherwise), current.

    Raises (never creating a MuJoCo context) when none could be made, so that a failure leaves the process usable.
    """
    gl = os.environ.get("MUJOCO_GL", "").strip().lower()
    if gl in ("disable", "disabled", "off", "false", "0"):
        raise RuntimeError(f"rendering is disabled by MUJOCO_GL={gl}")
    if gl == "egl":
        from mujoco.egl import GLContext
    elif gl == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        from mujoco.rendering.classic import gl_context

        GLContext = getattr(gl_context, "GLContext", None)
        if GLContext is None:
            raise RuntimeError(f"mujoco has no OpenGL context class for MUJOCO_GL={gl or '(unset)'}")
    context = GLContext(width, height)
    # GLFW without a display returns no window and only warns; a MuJoCo context made then would poison the process.
    if not getattr(context, "_context", True):
        context.free()
        raise RuntimeError(f"no OpenGL context under MUJOCO_GL={gl or '(unset: GLFW)'} (no display?)")
    context.make_current()
    return context


class _Offscreen:
    """A MuJoCo model's offscreen scene: ``mujoco.Renderer``'s RGB path, on the context of ``_gl_context``."""

    def __init__(self, model, width: int, height: int, max_geom: int):
        import mujoco

        self.width, self.height = int(width), int(height)
        if self.width < 1 or self.height < 1:
            raise ValueError(f"width and height must be positive, got {width} x {height}")
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        self.model = model
        self.scene = mujoco.MjvScene(model, maxgeom=max_geom)
        self.option = mujoco.MjvOption()
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._gl = None
        self._context = None
        self._gl = _gl_context(self.width, self.height)
        try:
            self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)
        except BaseException:
            self.close()
            raise

    def update(self, data, camera) -> None:
        import mujoco

        mujoco.mjv_updateScene(self.model, data, self.option, None, camera, mujoco.mjtCatBit.mjCAT_ALL.value,
                               self.scene)

    def add_geom(self, kind, size, pos, mat, rgba) -> None:
        """A decorative geom (not of the model) in the scene; dropped when the scene is full."""
        import mujoco

        scene = self.scene
        if scene.ngeom >= scene.maxgeom:
            return
        geom = scene.geoms[scene.ngeom]
        size = np.asarray(size, np.float64)
        mujoco.mjv_initGeom(geom, kind, size, np.asarray(pos, np.float64), np.asarray(mat, np.float64).reshape(9),
                            np.asarray(rgba, np.float32))
        geom.size[:] = size  # mjv_initGeom gives a cylinder size[0] for its half-height, seen in mujoco 4.0.1
        geom.objtype, geom.objid, geom.segid = mujoco.mjtObj.mjOBJ_UNKNOWN, -1, -1
        geom.category = mujoco.mjtCatBit.mjCAT_DECOR
        geom.transparent = rgba[3] < 1.0  # mjv_initGeom leaves it unset: blended only with it
        scene.ngeom += 1

    def render(self) -> np.ndarray:
        import mujoco

        if self._context is None:
            raise RuntimeError("render after close")
        self._gl.make_current()
        buffer = np.empty((self.height, self.width, 3), np.uint8)
        mujoco.mjr_render(self._rect, self.scene, self._context)
        mujoco.mjr_readPixels(buffer, None, self._rect, self._context)
        return np.ascontiguousarray(buffer[::-1])  # OpenGL's rows run bottom to top

    def close(self) -> None:
        if self._context is not None:
            self._gl.make_current()
            self._context.free()
            self._context = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None


def _probe(width: int = 16, height: int = 16) -> None:
    """A tiny render; raises where it fails (``check_renderer`` runs it in a subprocess)."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><light pos="0 0 2"/><geom type="sphere" size=".5" rgba="1 0 0 1"/>'
        "</worldbody></mujoco>")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    screen = _Offscreen(model, width, height, max_geom=16)
    try:
        camera = mujoco.MjvCamera()
        mujoco.mjv_defaultFreeCamera(model, camera)
        screen.update(data, camera)
        image = screen.render()
    finally:
        screen.close()
    if image.shape != (height, width, 3) or len(np.unique(image.reshape(-1, 3), axis=0)) < 2:
        raise RuntimeError("the test render came back blank")


def check_renderer(timeout: float = 120.0) -> str | None:
    """None if MuJoCo's offscreen renderer works here, else one line: what failed and what to install or set.

    Calls ``select_gl_backend()``, then renders a sphere at 16 x 16 in a subprocess with this environment (about
    a second): a failed attempt in this process could make the next one abort it (module docstring). ``-I`` keeps
    this module's folder (whose config.py, ops.py... could shadow other modules) off the subprocess' path."""
    gl = select_gl_backend() or "(unset)"
    try:
        done = subprocess.run([sys.executable, "-I", os.path.abspath(__file__), "--probe"], capture_output=True,
                              text=True, timeout=timeout, env=dict(os.environ))
    except subprocess.TimeoutExpired:
        return f"MuJoCo's offscreen renderer did not answer in {timeout:.0f} s under MUJOCO_GL={gl}: {_INSTALL_HINT}"
    if done.returncode == 0:
        return None
    lines = [line.strip() for line in (done.stdout + done.stderr).splitlines() if line.strip()]
    reasons = [line for line in lines if line.startswith("probe failed:")]
    if reasons:
        reason = reasons[-1][len("probe failed:"):].strip()
    elif done.returncode < 0:
        reason = f"the test process died of signal {-done.returncode}" + (f": {lines[-1]}" if lines else "")
    else:
        reason = lines[-1] if lines else f"exit status {done.returncode}"
    return f"MuJoCo's offscreen renderer failed under MUJOCO_GL={gl} ({reason[:300]}): {_INSTALL_HINT}"


# ----------------------------------------------------------------------------------------------------------------
# Environments.


def _base_env(vec_env):
    """The brax-interface env of a VecEnv (or the env itself), through any brax wrappers."""
    env = getattr(vec_env, "env", vec_env)
    return getattr(env, "unwrapped", env)


def _is_pointgoal(env) -> bool:
    module = sys.modules.get("spgjax.envs.pointgoal")  # a PointGoal exists only once its module is imported
    return module is not None and isinstance(env, module.PointGoal)


def control_dt(vec_env) -> float:
    """Seconds per env step: brax's ``env.dt``; PointGoal's timestep x substeps (0.02 s)."""
    env = _base_env(vec_env)
    if _is_pointgoal(env):
        return float(env.config.timestep * env.config.substeps)
    return float(env.dt)


def video_fps(vec_env) -> float:
    """Frames per second that play an episode in real time, 1 / ``control_dt`` (PointGoal 50, halfcheetah 20)."""
    return 1.0 / control_dt(vec_env)


def _host(tree):
    """``tree`` with its arrays on the host as numpy arrays (PRNG keys, which numpy cannot hold, left as they are)."""
    import jax

    def to_numpy(x):
        if isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            return x
        return np.asarray(x)

    return jax.tree.map(to_numpy, tree)


class Renderer:
    """Frames of one env's states through MuJoCo's offscreen renderer (``MUJOCO_GL`` read at creation).

    ``vec_env``: a ``spgjax.envs.VecEnv`` or its ``.env`` (a brax env, or PointGoal). ``frame(state)`` takes ONE
    unbatched brax State (host or device arrays) and returns uint8 [height, width, 3]. Holds an OpenGL context
    until ``close()`` (or ``with Renderer(...) as r:``).

    Brax envs: a camera tracking the body named "torso" from the side (3 m away, 15 degrees down; the body's
    subtree centre of mass is followed, as ``mode="trackcom"`` does), or the model's default free camera where
    there is no torso (reacher, pusher, inverted pendulums). PointGoal: a fixed camera 80 degrees down over the
    arena's centre, framing the placement extent. ``shadows`` (off by default) triples the time of a brax frame
    on a CPU's software OpenGL.
    """

    def __init__(self, vec_env, width: int = 480, height: int = 360, shadows: bool = False):
        import copy

        import mujoco

        select_gl_backend()
        self.env = env = _base_env(vec_env)
        self.pointgoal = _is_pointgoal(env)
        if self.pointgoal:
            source = env.mj_model
        else:
            # brax's envs hold the model in sys.mj_model; spgjax's -v5 envs (MJX) as mj_model.
            source = getattr(getattr(env, "sys", None), "mj_model", None) or getattr(env, "mj_model", None)
            if source is None:
                raise ValueError(f"{type(env).__name__} has no MuJoCo model to render (env.sys.mj_model)")
        model = copy.copy(source)  # colours and the framebuffer size change in the copy only
        self.camera = camera = mujoco.MjvCamera()
        max_geom = 2 * model.ngeom + 100
        if self.pointgoal:
            cfg = env.config
            max_geom += cfg.num_hazards + cfg.num_vases + 1
            for geom in range(model.ngeom):
                name = model.geom(geom).name
                if name.startswith("vase"):  # the vase slots: every vase is drawn from info instead
                    model.geom_group[geom] = _HIDDEN_GROUP
                    model.geom_rgba[geom, 3] = 0.0
                elif name == "floor":
                    model.geom_rgba[geom] = FLOOR_RGBA
                elif name in ("agent", "pointarrow"):
                    model.geom_rgba[geom] = ROBOT_RGBA if name == "agent" else (0.45, 0.1, 0.1, 1.0)
            # The model has no light, only MuJoCo's headlight: brighter, so the floor reads light grey from above.
            model.vis.headlight.ambient[:] = 0.35
            model.vis.headlight.diffuse[:] = 0.65
            camera.type = mujoco.mjtCamera.mjCAMERA_FREE
            camera.lookat[:] = (0.0, 0.0, 0.0)
            camera.azimuth, camera.elevation = 90.0, -80.0
            # The extent plus the largest marker, inside the vertical field of view with a margin for the tilt.
            half = cfg.placement_extent + max(cfg.hazard_size, cfg.goal_size, cfg.vase_size)
            fovy = np.deg2rad(model.vis.global_.fovy)
            camera.distance = 1.1 * half / np.tan(fovy / 2) + 0.3
        else:
            torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso")
            if torso >= 0:
                camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
                camera.trackbodyid = torso
                camera.fixedcamid = -1
                camera.distance, camera.azimuth, camera.elevation = 3.0, 90.0, -15.0
            else:
                mujoco.mjv_defaultFreeCamera(model, camera)
                camera.azimuth, camera.elevation = 90.0, -30.0
        self.model = model
        self.data = mujoco.MjData(model)
        self._screen = _Offscreen(model, width, height, max_geom)
        self._screen.option.geomgroup[_HIDDEN_GROUP] = 0
        # Shadows are most of a frame on a CPU (llvmpipe, 480 x 360: halfcheetah 93 ms with, 27 ms without).
        self._screen.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        self.width, self.height = self._screen.width, self._screen.height

    def frame(self, state) -> np.ndarray:
        """uint8 [height, width, 3] of one unbatched brax State."""
        import mujoco

        if self._screen is None:
            raise RuntimeError("Renderer.frame after close()")
        pipeline = state.pipeline_state
        q = getattr(pipeline, "q", None)
        if q is None:
            q = pipeline.qpos
        q = np.asarray(q, np.float64)
        if q.shape != (self.model.nq,):
            raise ValueError(f"frame takes one unbatched state with {self.model.nq} generalized coordinates, got "
                             f"shape {q.shape}; index a batch or trajectory first")
        data = self.data
        data.qpos[:] = q
        data.qvel[:] = 0.0
        if self.model.nmocap and hasattr(pipeline, "mocap_pos"):
            data.mocap_pos[:], data.mocap_quat[:] = np.asarray(pipeline.mocap_pos), np.asarray(pipeline.mocap_quat)
        mujoco.mj_forward(self.model, data)
        screen = self._screen
        screen.update(data, self.camera)
        if self.pointgoal:
            self._add_markers(state.info)
        return screen.render()

    def _add_markers(self, info) -> None:
        import mujoco

        cfg = self.env.config
        cylinder, box = mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_BOX
        eye = np.eye(3)
        screen = self._screen
        for xy in np.asarray(info["hazards_xy"], np.float64).reshape(-1, 2):
            screen.add_geom(cylinder, (cfg.hazard_size, cfg.hazard_size, 0.01), (xy[0], xy[1], 0.01), eye,
                            HAZARD_RGBA)
        goal = np.asarray(info["goal_xy"], np.float64)
        half = cfg.goal_size / 2  # Safety Gym's goal: a cylinder as tall as its radius, standing on the floor
        screen.add_geom(cylinder, (cfg.goal_size, cfg.goal_size, half), (goal[0], goal[1], half), eye, GOAL_RGBA)
        vases = np.asarray(info.get("vases_qpos", np.zeros((0, 7))), np.float64)
        mat = np.zeros(9)
        for vase in vases.reshape(-1, vases.shape[-1]) if vases.size else ():
            if vase.shape[0] == 3:  # planar vases: x, y, yaw
                pos = (vase[0], vase[1], cfg.vase_size)
                quat = np.array([np.cos(vase[2] / 2), 0.0, 0.0, np.sin(vase[2] / 2)])
            else:  # free joints: position, quaternion (w x y z)
                pos, quat = vase[:3], vase[3:7] / max(np.linalg.norm(vase[3:7]), 1e-12)
            mujoco.mju_quat2Mat(mat, quat)
            screen.add_geom(box, (cfg.vase_size,) * 3, pos, mat, VASE_RGBA)

    def close(self) -> None:
        if getattr(self, "_screen", None) is not None:
            self._screen.close()
            self._screen = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


def _unstack(states) -> list:
    """A list of states, or the states of a trajectory stacked along a leading time axis, as a list (on host)."""
    import jax

    if isinstance(states, (list, tuple)):
        return list(states)
    host = _host(states)
    leaves = jax.tree.leaves(host.pipeline_state)
    if not leaves or leaves[0].ndim == 0:
        raise ValueError("states: a list of states or one trajectory stacked along a leading time axis")
    return [jax.tree.map(lambda x, t=t: x[t], host) for t in range(leaves[0].shape[0])]


def frames(vec_env, states, width: int = 480, height: int = 360) -> list[np.ndarray]:
    """uint8 [H, W, 3] frames of ``states``: a list of unbatched brax States, or one State whose leaves have a
    leading time axis (a ``lax.scan`` trajectory of one env). One Renderer, closed at the end."""
    states = _unstack(states)
    with Renderer(vec_env, width, height) as renderer:
        return [renderer.frame(state) for state in states]


# ----------------------------------------------------------------------------------------------------------------
# Files.


def _checked(frames_: Iterable[np.ndarray]):
    shape = None
    for index, image in enumerate(frames_):
        image = np.asarray(image)
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[-1] != 3:
            raise ValueError(f"frame {index}: expected uint8 [H, W, 3], got {image.dtype} {image.shape}")
        if shape is None:
            shape = image.shape
        elif image.shape != shape:
            raise ValueError(f"frame {index} is {image.shape}, the first was {shape}")
        yield image
    if shape is None:
        raise ValueError("no frames to write")


def _gif_timing(fps: float) -> tuple[int, int]:
    """(keep every step-th frame, delay in centiseconds) for a GIF at about ``fps``: GIF delays are whole
    centiseconds, and browsers play delays under 2 cs at 10 cs, so faster clips keep every step-th frame, the first
    step whose delay rounds to within 10% of real time."""
    delay = 100.0 / fps  # centiseconds per frame
    first = max(1, int(np.ceil(2.0 / delay - 1e-9)))

    def error(step):  # relative error of the played speed
        return abs(max(2, round(step * delay)) - step * delay) / (step * delay)

    steps = range(first, 2 * first + 1)
    step = next((k for k in steps if error(k) <= 0.1 + 1e-9), min(steps, key=error))
    return step, max(2, int(round(step * delay)))


def write_video(path: str | os.PathLike, frames_: Iterable[np.ndarray], fps: float) -> str:
    """Write uint8 [H, W, 3] frames to ``path`` (.mp4 or .gif) at ``fps``; returns the path.

    .gif through Pillow: delays are whole centiseconds (50 fps plays at 50, 30 fps at 33); above 50 fps every k-th
    frame is kept (browsers slow delays under 20 ms to 100 ms; hopper's 125 fps keeps every 4th frame and plays
    at 33 fps, 6% fast); Pillow merges identical consecutive frames into one longer frame. .mp4 (H.264) through
    imageio with imageio-ffmpeg; an odd width or height is scaled up to even by imageio. The file is written
    under a temporary name in the same folder and renamed when complete, so a failure leaves nothing behind.
    ``frames_`` may be any iterable (a generator renders as it writes).
    """
    path = os.fspath(path)
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"video file {path!r}: the name must end in .mp4 or .gif")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    if suffix == ".mp4":
        try:
            import imageio.v2 as imageio
            import imageio_ffmpeg  # noqa: F401 - the ffmpeg binary imageio's writer needs
        except ImportError as err:
            raise ImportError(_MP4_HINT) from err
    folder = os.path.dirname(os.path.abspath(path))
    handle, temporary = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=f".tmp{suffix}", dir=folder)
    os.close(handle)
    try:
        if suffix == ".gif":
            from PIL import Image

            step, centiseconds = _gif_timing(fps)
            images = (Image.fromarray(image) for index, image in enumerate(_checked(frames_)) if index % step == 0)
            first = next(images)
            first.save(temporary, format="GIF", save_all=True, append_images=images, duration=10 * centiseconds,
                       loop=0)
        else:
            # imageio-ffmpeg starts ffmpeg through subprocess with preexec_fn=os.setpgrp (so that Ctrl-C does not
            # reach it), which makes Python fork with its at-fork hooks, and JAX's hook warns that os.fork() "will
            # likely lead to a deadlock". It cannot here: the child calls setpgrp and execs ffmpeg at once, touching
            # none of JAX's threads or locks. That one warning is silenced, around the writer only.
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", r"os\.fork\(\) was called", RuntimeWarning)
                writer = imageio.get_writer(temporary, format="FFMPEG", mode="I", fps=float(fps), codec="libx264",
                                            macro_block_size=2, ffmpeg_log_level="error")
                try:
                    for image in _checked(frames_):
                        writer.append_data(image)
                finally:
                    writer.close()
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)  # mkstemp's 0600 would leave the video unreadable to others
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.remove(temporary)
        raise
    return path


def brax_html(vec_env, states, height: int | str = 480) -> str:
    """A standalone HTML page of a Brax env's states in Brax's three.js viewer (``brax.io.html.render``).

    ``states``: brax States (or their pipeline states), a list or a trajectory stacked along a leading time axis.
    The page loads its JavaScript viewer from CDNs (jsDelivr, unpkg), so it needs the network to display.
    PointGoal has no page: its hazards and goal are not bodies of its model, so Brax's viewer cannot show them.
    """
    env = _base_env(vec_env)
    if _is_pointgoal(env):
        raise ValueError("PointGoal cannot be shown in Brax's HTML viewer (its hazards and goal are not bodies of "
                         "the model); use --video out.mp4 or out.gif instead")
    sys_ = getattr(env, "sys", None)
    if sys_ is None or not hasattr(env, "dt"):
        raise ValueError(f"{type(env).__name__} is not a Brax pipeline env with a System to show")
    from brax.io import html

    pipeline = [getattr(state, "pipeline_state", state) for state in _unstack(states)]
    pipeline = [_host(state) for state in pipeline]
    return html.render(sys_.tree_replace({"opt.timestep": env.dt}), pipeline, height=height)


def _probe_main(argv: Sequence[str]) -> int:
    try:
        _probe()
    except Exception as err:  # noqa: BLE001 - reported as one line to check_renderer
        first = (str(err).strip().splitlines() or [""])[0]
        print(f"probe failed: {type(err).__name__}" + (f": {first}" if first else ""), flush=True)
        return 1
    return 0


if __name__ == "__main__" and sys.argv[1:2] == ["--probe"]:
    raise SystemExit(_probe_main(sys.argv[2:]))
