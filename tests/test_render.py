"""spgjax/render.py: offscreen frames of PointGoal and a Brax env, GIF/MP4 writing, Brax's HTML page.

MUJOCO_GL: spgjax.render reads it when a Renderer is made (it creates the EGL/OSMesa context itself), so it does
not matter that other test modules of the same xdist worker imported mujoco first; importing spgjax.render sets
MUJOCO_GL=egl where it is unset and there is no display.
"""

import os

import jax
import numpy as np
import pytest

from spgjax import render  # noqa: I001 - first: picks the GL backend (render.select_gl_backend)
from spgjax.envs import make_env

W, H = 64, 48


@pytest.fixture(scope="module")
def renderer_ok():
    reason = render.check_renderer()
    if reason is not None:
        pytest.skip(reason)


@pytest.fixture(scope="module")
def cheetah():
    env = make_env("halfcheetah")
    # Three random initial poses; eager (0.5 s each) is faster than compiling reset (4 s).
    states = [env.env.reset(jax.random.key(i)) for i in range(3)]
    return env, states


def _distinct(image):
    return len(np.unique(image.reshape(-1, 3), axis=0))


def _frames(n, w=W, h=H):
    """n different synthetic frames (GIF writers merge identical consecutive ones)."""
    out = []
    for i in range(n):
        image = np.zeros((h, w, 3), np.uint8)
        image[:, : (i + 1) * w // (n + 1)] = (200, 30 + 20 * i, 90)
        out.append(image)
    return out


def test_select_gl_backend(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    monkeypatch.setattr(render.platform, "system", lambda: "Linux")
    assert render.select_gl_backend() == "egl" and os.environ["MUJOCO_GL"] == "egl"
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    assert render.select_gl_backend() == "osmesa"  # a choice already made is kept
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.setenv("DISPLAY", ":0")
    assert render.select_gl_backend() == ""  # a display: MuJoCo's default (GLFW)


def _pointgoal_state(env, key):
    """A PointGoal state at rest on a sampled layout, as ``PointGoal.reset`` makes it, less the MJX forward pass
    (compiling it takes 10-20 s on the 2-core CPU; a frame reads only ``pipeline_state.qpos`` and the markers'
    ``info``, whose names and shapes are checked against ``reset``'s here)."""
    from types import SimpleNamespace

    from spgjax.envs import pointgoal as pg

    cfg = env.env.config
    layout = jax.jit(pg.sample_layout, static_argnums=1)(key, cfg)
    qpos = np.array(env.env.mj_model.qpos0)
    qpos[:3] = [*np.asarray(layout["agent_xy"]), float(layout["agent_yaw"])]
    yaw = np.asarray(layout["vases_yaw"])
    vases = np.concatenate([np.asarray(layout["vases_xy"]), np.full((cfg.num_vases, 1), cfg.vase_size),
                            np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], -1)], -1)
    info = dict(goal_xy=np.asarray(layout["goal_xy"]), hazards_xy=np.asarray(layout["hazards_xy"]), vases_qpos=vases)
    real = jax.eval_shape(env.env.reset, key)
    assert real.pipeline_state.qpos.shape == qpos.shape
    assert {k: real.info[k].shape for k in info} == {k: v.shape for k, v in info.items()}
    return SimpleNamespace(pipeline_state=SimpleNamespace(qpos=qpos), info=info)


def _count(image, channel):
    """Pixels where ``channel`` (0 r, 1 g, 2 b, or a tuple of two for teal) stands 40 above the others."""
    rgb = [image[..., i].astype(int) for i in range(3)]
    high = (channel,) if isinstance(channel, int) else channel
    low = [i for i in range(3) if i not in high]
    return int(np.sum(np.all([rgb[h] > rgb[lo] + 40 for h in high for lo in low], axis=0)))


def test_pointgoal_frame_shows_markers(renderer_ok):
    env = make_env("pointgoal1")
    state = _pointgoal_state(env, jax.random.key(0))
    with render.Renderer(env, W, H) as renderer:
        image = renderer.frame(state)
        batched = type(state)(pipeline_state=type(state)(qpos=np.stack([state.pipeline_state.qpos] * 2)),
                              info=state.info)
        with pytest.raises(ValueError, match="unbatched"):
            renderer.frame(batched)
        # The model's vase body is hidden: the vase is drawn from info["vases_qpos"].
        vase_geoms = [g for g in range(renderer.model.ngeom) if renderer.model.geom(g).name.startswith("vase")]
        assert vase_geoms and all(renderer.model.geom_group[g] == 5 for g in vase_geoms)
        assert all(env.env.mj_model.geom_group[g] == 0 for g in vase_geoms)  # in the renderer's copy only
    assert image.shape == (H, W, 3) and image.dtype == np.uint8
    assert _distinct(image) > 1
    assert _count(image, 1) > 0, "no green goal marker"
    assert _count(image, 2) > 0, "no blue hazard marker"
    assert _count(image, (1, 2)) > 0, "no teal vase"
    assert render.video_fps(env) == pytest.approx(50.0)


def test_brax_frames(renderer_ok, cheetah):
    env, states = cheetah
    shots = render.frames(env, states, W, H)
    assert len(shots) == 3 and all(s.shape == (H, W, 3) and s.dtype == np.uint8 for s in shots)
    assert _distinct(shots[0]) > 1
    # A trajectory stacked along a leading time axis gives the same frames as the list.
    stacked = jax.tree.map(lambda *x: np.stack(x), *states)
    np.testing.assert_array_equal(np.stack(render.frames(env, stacked, W, H)), np.stack(shots))
    assert render.video_fps(env) == pytest.approx(20.0)


def test_write_gif(tmp_path):
    path = tmp_path / "clip.gif"
    assert render.write_video(path, _frames(5), fps=50) == str(path)
    from PIL import Image

    with Image.open(path) as gif:
        assert gif.n_frames == 5 and gif.size == (W, H)
        assert gif.info["duration"] == 20
    assert sorted(os.listdir(tmp_path)) == ["clip.gif"]


def test_write_mp4(tmp_path):
    import warnings

    imageio = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    path = tmp_path / "clip.mp4"
    jax.devices()  # JAX's backends up: they install its os.fork() warning, which imageio-ffmpeg's start of ffmpeg hits
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        render.write_video(path, _frames(6), fps=20)
    assert not [w for w in caught if "os.fork()" in str(w.message)]  # write_video silences that one (issue 47)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", r"os\.fork\(\) was called", RuntimeWarning)  # the reader starts ffmpeg too
        reader = imageio.get_reader(path)
        try:
            assert reader.count_frames() == 6
            assert reader.get_meta_data()["fps"] == pytest.approx(20.0)
        finally:
            reader.close()
    assert sorted(os.listdir(tmp_path)) == ["clip.mp4"]


def test_mp4_without_imageio(tmp_path, monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "imageio", None)  # makes `import imageio.v2` fail
    monkeypatch.setitem(__import__("sys").modules, "imageio.v2", None)
    with pytest.raises(ImportError, match=r"pip install 'spgjax\[video\]'"):
        render.write_video(tmp_path / "clip.mp4", _frames(2), fps=20)
    assert os.listdir(tmp_path) == []


def test_bad_suffix_and_failed_write_leave_nothing(tmp_path):
    with pytest.raises(ValueError, match=r"\.mp4 or \.gif"):
        render.write_video(tmp_path / "clip.avi", _frames(2), fps=20)

    def broken():
        yield from _frames(2)
        raise RuntimeError("renderer died")

    for name in ("clip.gif", "clip.mp4"):
        if name.endswith(".mp4") and not _has_imageio():
            continue
        with pytest.raises(RuntimeError, match="renderer died"):
            render.write_video(tmp_path / name, broken(), fps=20)
    with pytest.raises(ValueError, match="frame 1"):
        render.write_video(tmp_path / "clip.gif", [_frames(1)[0], np.zeros((H, W), np.uint8)], fps=20)
    assert os.listdir(tmp_path) == []


def _has_imageio():
    try:
        import imageio.v2  # noqa: F401
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return False
    return True


def test_brax_html(cheetah):
    env, states = cheetah
    page = render.brax_html(env, states)
    assert isinstance(page, str) and "<html" in page
    with pytest.raises(ValueError, match="--video"):
        render.brax_html(make_env("pointgoal1"), states)
