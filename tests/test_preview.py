"""`warpsph preview` (warpsph/io/preview.py): PNG images of particles and surfaces from Warp kernels."""
import numpy as np
import pytest

from warpsph.cli import main
from warpsph.io.preview import default_camera, read_png, render, write_png


def test_png_writer_round_trip(tmp_path):
    img = (np.arange(5 * 7 * 3) % 256).astype(np.uint8).reshape(5, 7, 3)
    write_png(tmp_path / "x.png", img)
    data = (tmp_path / "x.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR" and data.endswith(b"IEND\xaeB`\x82")
    np.testing.assert_array_equal(read_png(tmp_path / "x.png"), img)


def test_camera_frames_the_box():
    cam = default_camera((0, 0, 0), (1, 1, 1), 640, 480)
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    d = corners - cam.eye
    z = d @ cam.forward
    sx = 320 + cam.focal * (d @ cam.right) / z
    sy = 240 - cam.focal * (d @ cam.up) / z
    assert np.all(z > 0) and np.all((sx > 0) & (sx < 640)) and np.all((sy > 0) & (sy < 480))


def test_render_particles_and_mesh_draw_where_they_are():
    """One red particle in front of the camera: red pixels around the image centre only."""
    cam = default_camera((-1, -1, -1), (1, 1, 1), 64, 48)
    img = render(cam, floor_y=-1.0, lo=(-1, -1, -1), hi=(1, 1, 1), positions=[[0, 0, 0]], radius=0.3,
                 colors=[[1.0, 0.0, 0.0]])
    red = (img[..., 0] > 120) & (img[..., 1] < 60) & (img[..., 2] < 60)
    ys, xs = np.nonzero(red)
    assert red.sum() > 30 and abs(xs.mean() - 32) < 3 and abs(ys.mean() - 24) < 3
    empty = render(cam, floor_y=-1.0, lo=(-1, -1, -1), hi=(1, 1, 1))
    v = np.array([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0, 0.5, 0]], float)
    tri = render(cam, floor_y=-1.0, lo=(-1, -1, -1), hi=(1, 1, 1), vertices=v, triangles=[[0, 1, 2]])
    changed = np.any(tri != empty, axis=2)
    assert changed[24, 32] and not changed[2, 2]


def test_preview_command_particles_and_surface(lattice_block, write_particles, tmp_path, capsys):
    pos = lattice_block(6, origin=(0.05, 0.0, 0.05))
    run = write_particles(tmp_path / "run.usdc", [(pos, np.zeros_like(pos)), (pos + [0, 0.01, 0], np.zeros_like(pos))],
                          color_by="speed")
    assert main(["preview", str(run), "-o", str(tmp_path / "p.png")]) == 0
    assert "warpsph: preview: frame 1, 216 particles, 640 x 480 in" in capsys.readouterr().out
    img = read_png(tmp_path / "p.png")
    assert img.shape == (480, 640, 3)
    background = render(default_camera((0, 0, 0), (1, 1, 1), 8, 6), floor_y=0.0, lo=(0, 0, 0), hi=(1, 1, 1))
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 200  # shaded spheres, not a flat fill
    blueish = (img[..., 2].astype(int) - img[..., 0]) > 60
    assert blueish.sum() > 2000 and background.shape == (6, 8, 3)

    assert main(["surface", str(run), "-q"]) == 0
    assert main(["preview", str(tmp_path / "run.surface.usdc"), "--surface", "--frame", "0", "-q",
                 "-o", str(tmp_path / "s.png"), "--width", "320", "--height", "240"]) == 0
    s = read_png(tmp_path / "s.png")
    assert s.shape == (240, 320, 3) and ((s[..., 2].astype(int) - s[..., 0]) > 60).sum() > 1000
    # nothing a user made is overwritten
    assert main(["preview", str(run), "-q", "-o", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.1.png").exists()


@pytest.mark.parametrize("argv, message", [
    (["--frame", "9"], "--frame: no frame 9.0 (the file has frames 0 to 1)"),
    (["--surface"], "--surface: no surface mesh"),
    (["-o", "{tmp}/x.jpg"], "--output: the output must end in .png, .gif or .mp4"),
])
def test_preview_errors(lattice_block, write_particles, tmp_path, capsys, argv, message):
    run = write_particles(tmp_path / "run.usdc", [(lattice_block(3), np.zeros((27, 3)))] * 2, walls=False)
    argv = [a.format(tmp=tmp_path) for a in argv]
    if "-o" not in argv:
        argv += ["-o", str(tmp_path / "x.png")]
    assert main(["preview", str(run), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("warpsph: error: ") and err.count("\n") == 1 and message in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.usdc"]


def test_version_and_scene_list(capsys):
    import warpsph

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"warpsph {warpsph.__version__}"
    assert main(["scenes"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = [line.split()[0] for line in lines]
    assert "splash_3d" in names and "dam_break" in names
    assert all("/" not in line.split()[0] and len(line.split()) > 3 for line in lines)  # names + descriptions
    assert any(line.startswith("dam_break ") and "3D dam break benchmark" in line for line in lines)  # its first comment line


def _moving_block(lattice_block, write_particles, path, frames=3, **kw):
    """A 4^3 block falling 0.05 m per frame inside the tank: a run whose frames differ."""
    pos = lattice_block(4, origin=(0.1, 0.15, 0.1))
    return write_particles(path, [(pos - [0, 0.05 * k, 0], np.zeros_like(pos)) for k in range(frames)], **kw)


def test_preview_gif_frames_size_and_motion(lattice_block, write_particles, tmp_path, capsys):
    pytest.importorskip("PIL")
    from PIL import Image

    run = _moving_block(lattice_block, write_particles, tmp_path / "run.usdc", frames=4)
    assert main(["preview", str(run), "--frames", "1:3", "--fps", "10", "--width", "160", "--height", "120",
                 "-o", str(tmp_path / "a.gif")]) == 0
    out = capsys.readouterr()
    assert "warpsph: preview: frames 1 to 3 (3 images, up to 64 particles), 160 x 120 at 10 fps" in out.out
    assert "3/3" in out.err  # the progress bar
    with Image.open(tmp_path / "a.gif") as gif:
        assert gif.format == "GIF" and gif.size == (160, 120) and gif.n_frames == 3
        assert gif.info["duration"] == 100 and gif.info["loop"] == 0
        images = []
        for k in range(gif.n_frames):
            gif.seek(k)
            images.append(np.asarray(gif.convert("RGB"), dtype=int))
    for a, b in zip(images, images[1:]):
        assert (np.abs(a - b).sum(axis=2) > 60).sum() > 50  # the block moved
    # the camera is the same for every frame: the floor's far corner (top rows) is unchanged
    assert np.abs(images[0][:10] - images[2][:10]).max() < 40
    # the block falls: its pixels move down the image frame by frame
    blue = [((im[..., 2] - im[..., 0]) > 60) for im in images]
    ys = [np.nonzero(b)[0].mean() for b in blue]
    assert ys[0] < ys[1] < ys[2]
    # an existing file is never replaced
    assert main(["preview", str(run), "-q", "-o", str(tmp_path / "a.gif")]) == 0
    assert (tmp_path / "a.1.gif").exists() and not capsys.readouterr().out
    with Image.open(tmp_path / "a.1.gif") as gif:
        assert gif.n_frames == 4 and gif.size == (640, 480)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.1.gif", "a.gif", "run.usdc"]


def test_preview_mp4_is_readable(lattice_block, write_particles, tmp_path, capsys):
    pytest.importorskip("imageio_ffmpeg")
    import imageio_ffmpeg

    run = _moving_block(lattice_block, write_particles, tmp_path / "run.usdc", frames=3)
    assert main(["preview", str(run), "-q", "--width", "160", "--height", "120", "-o", str(tmp_path / "a.mp4")]) == 0
    data = (tmp_path / "a.mp4").read_bytes()
    assert data[4:8] == b"ftyp"
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "a.mp4"))
    meta = next(reader)
    frames = [np.frombuffer(f, np.uint8).reshape(120, 160, 3).astype(int) for f in reader]
    assert meta["size"] == (160, 120) and meta["fps"] == 24 and len(frames) == 3
    assert (np.abs(frames[0] - frames[2]).sum(axis=2) > 60).sum() > 50
    # odd sizes are padded to even ones (H.264)
    assert main(["preview", str(run), "-q", "--width", "81", "--height", "61", "--frames", "0:1",
                 "-o", str(tmp_path / "odd.mp4")]) == 0
    assert imageio_ffmpeg.count_frames_and_secs(str(tmp_path / "odd.mp4"))[0] == 2


@pytest.mark.parametrize("argv, message", [
    (["--frames", "0:1", "-o", "{tmp}/x.png"], "x.png: --output: --frames needs an animation (.gif or .mp4)"),
    (["--frame", "1", "-o", "{tmp}/x.gif"], "--frame: is for a .png; an animation takes --frames A:B"),
    (["--frames", "5:7", "-o", "{tmp}/x.gif"], "--frames: no frame in '5:7' (the file has frames 0 to 1)"),
    (["--surface", "-o", "{tmp}/x.mp4"], "--surface: no surface mesh"),
    (["-o", "{tmp}/x.webm"], "--output: the output must end in .png, .gif or .mp4"),
])
def test_preview_animation_errors(lattice_block, write_particles, tmp_path, capsys, argv, message):
    run = write_particles(tmp_path / "run.usdc", [(lattice_block(3), np.zeros((27, 3)))] * 2, walls=False)
    argv = [a.format(tmp=tmp_path) for a in argv]
    assert main(["preview", str(run), "-q", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("warpsph: error: ") and err.count("\n") == 1 and message in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.usdc"]


@pytest.mark.parametrize("suffix, module, message", [
    (".gif", "PIL", 'a GIF needs Pillow: pip install "warpsph[preview]"'),
    (".mp4", "imageio_ffmpeg", 'an MP4 needs ffmpeg (imageio-ffmpeg): pip install "warpsph[preview]"'),
])
def test_preview_animation_without_the_extra(lattice_block, write_particles, tmp_path, capsys, monkeypatch,
                                             suffix, module, message):
    import sys

    monkeypatch.setitem(sys.modules, module, None)  # import fails as if not installed
    monkeypatch.setenv("PATH", str(tmp_path / "nothing"))  # and no system ffmpeg
    run = write_particles(tmp_path / "run.usdc", [(lattice_block(3), np.zeros((27, 3)))] * 2, walls=False)
    assert main(["preview", str(run), "-o", str(tmp_path / f"x{suffix}")]) == 2
    err = capsys.readouterr().err
    assert err == f"warpsph: error: {tmp_path / f'x{suffix}'}: --output: {message}\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.usdc"]


def test_preview_draws_obstacles_where_they_move(lattice_block, tmp_path):
    """A grey plate obstacle moved by its time-sampled transform: grey pixels follow it, frame by frame."""
    from warpsph.io.preview import _particle_colors, framing_box, render_frame
    from warpsph.io.surface import open_particles
    from warpsph.io.usd import UsdWriter

    pos = lattice_block(3, origin=(0.02, 0.0, 0.02))
    plate = np.array([[0.1, 0.0, 0.1], [0.2, 0.0, 0.1], [0.2, 0.0, 0.2], [0.1, 0.0, 0.2]]) + [0, 0.05, 0]
    with UsdWriter(tmp_path / "run.usdc", fps=24, dimension=3, particle_radius=0.01) as w:
        w.add_mesh_obstacle("Plate", plate, [[0, 2, 1], [0, 3, 2]], inside=False)
        for k in range(2):
            w.set_obstacle_transform("Plate", k, np.array([[1, 0, 0, 0], [0, 1, 0, 0.1 * k], [0, 0, 1, 0], [0, 0, 0, 1.0]]))
            w.write_frame(k, positions=pos, velocities=np.zeros_like(pos), ids=np.arange(len(pos)))
    particles = open_particles(tmp_path / "run.usdc")
    lo, hi = framing_box(particles, particles.times)
    assert hi[1] >= 0.15 - 1e-6  # the plate's highest pose is in the frame
    cam = default_camera(lo, hi, 160, 120)
    rows = []
    colors = _particle_colors(particles, 0.0, len(pos))
    bare = render(cam, floor_y=float(lo[1]), lo=lo, hi=hi, positions=pos, radius=0.01, colors=colors).astype(int)
    for t in particles.times:
        img = render_frame(particles, t, cam, lo, hi)[0].astype(int)
        plate_px = np.any(img != bare, axis=2)  # what the obstacle changed
        grey = plate_px & (np.abs(img[..., 0] - img[..., 2]) < 30)
        assert ((img[..., 2] - img[..., 0]) > 60).sum() > 20 and grey.sum() > 0.9 * plate_px.sum()
        rows.append(np.nonzero(plate_px)[0])
    assert len(rows[0]) > 100 and len(rows[1]) > 100
    assert rows[1].mean() < rows[0].mean() - 5  # lifted by 0.1 m: higher up in the image
