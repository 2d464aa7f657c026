"""The robot cache: a compiled robot is the robot yourdfpy and trimesh give, later loads
need neither, a changed mesh misses, and damaged, foreign or linked files are never
trusted."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from hgcli.robot import cache, load_robot
from hgcli.robot.description import _load_cached
from hgcli.robot.geometry import MEMO_KEY, RobotGeometry
from hgcli.robot.meshes import _load_mesh_file, link_mesh
from hgcli.robot.model import RobotModel
from tests.robot.urdfs import KR5_DIR, write_seven_axis


@pytest.fixture
def xdg(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """An empty user cache folder, and no robot remembered in this process."""
    home = tmp_path / "xdg"
    monkeypatch.setenv("XDG_CACHE_HOME", str(home))
    monkeypatch.delenv("HGCLI_ROBOT_CACHE", raising=False)
    _load_cached.cache_clear()
    yield home / "hgcli" / "robots"
    _load_cached.cache_clear()


def fresh(spec: str | Path) -> RobotModel:
    """A load as a new process makes it (nothing remembered of robots or mesh files)."""
    _load_cached.cache_clear()
    _load_mesh_file.cache_clear()
    return load_robot(spec)


def uncached(spec: str | Path, monkeypatch: pytest.MonkeyPatch) -> RobotModel:
    with monkeypatch.context() as m:
        m.setenv("HGCLI_ROBOT_CACHE", "off")
        return fresh(spec)


def assert_same_robot(a: RobotModel, b: RobotModel) -> None:
    assert (a.name, a.base_link, a.tip_link, a.link_names) == \
        (b.name, b.base_link, b.tip_link, b.link_names)
    assert all(
        (ja.name, ja.type, ja.parent, ja.child, ja.lower, ja.upper, ja.max_velocity,
         ja.max_acceleration, ja.max_jerk) == (jb.name, jb.type, jb.parent, jb.child,
                                               jb.lower, jb.upper, jb.max_velocity,
                                               jb.max_acceleration, jb.max_jerk)
        and np.array_equal(ja.axis, jb.axis) for ja, jb in zip(a.joints, b.joints, strict=True))
    np.testing.assert_array_equal(a.segment_origins, b.segment_origins)
    assert a.link_segment == b.link_segment
    for name in a.link_names:
        np.testing.assert_array_equal(a.link_offset[name], b.link_offset[name])
        for ta, tb in ((a.visuals, b.visuals), (a.collisions, b.collisions)):
            assert len(ta[name]) == len(tb[name])
            for ga, gb in zip(ta[name], tb[name], strict=True):
                assert (ga.kind, ga.path, ga.uri, ga.scale, ga.size, ga.radius, ga.length,
                        ga.rgba) == (gb.kind, gb.path, gb.uri, gb.scale, gb.size,
                                     gb.radius, gb.length, gb.rgba)
                np.testing.assert_array_equal(ga.origin, gb.origin)


def assert_geometry_is_trimesh(robot: RobotModel, reference: RobotModel) -> None:
    """The cached arrays are what trimesh makes of the description's meshes."""
    geometry = robot.memo[MEMO_KEY]
    assert isinstance(geometry, RobotGeometry)
    for name in reference.link_names:
        for kind in ("collision", "visual"):
            mesh = link_mesh(reference, name, kind)  # type: ignore[arg-type]
            got = geometry.meshes(kind).get(name)  # type: ignore[arg-type]
            if mesh is None:
                assert got is None
                continue
            assert got is not None
            np.testing.assert_array_equal(got.vertices, mesh.vertices)
            np.testing.assert_array_equal(got.faces, mesh.faces)
            if kind == "collision":
                hull = geometry.hulls[name]
                np.testing.assert_allclose(hull.vertices, mesh.convex_hull.vertices)
                assert hull.normals is not None
                np.testing.assert_allclose(hull.normals, mesh.convex_hull.face_normals)


@pytest.mark.parametrize("spec", ["kr5_arc", "seven"])
def test_a_compiled_robot_is_the_robot_the_urdf_gives(
        xdg: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, spec: str) -> None:
    target: str | Path = spec if spec == "kr5_arc" else write_seven_axis(tmp_path)
    reference = uncached(target, monkeypatch)
    assert reference.cache_key is None and not xdg.exists()
    first = fresh(target)            # compiles and writes the cache
    assert first.cache_key is not None
    assert [p.name for p in xdg.iterdir()] == [f"{first.cache_key}.npz"]
    second = fresh(target)           # reads it
    assert second is not first and second.cache_key == first.cache_key
    assert_same_robot(second, reference)
    assert_geometry_is_trimesh(second, reference)
    q = np.linspace(-0.5, 0.5, reference.dof)
    np.testing.assert_array_equal(second.fk(q), reference.fk(q))


def test_a_cached_load_imports_neither_yourdfpy_nor_trimesh(xdg: Path) -> None:
    fresh("kr5_arc")
    code = ("import sys\nfrom hgcli.robot import load_robot\n"
            "from hgcli.robot.geometry import robot_geometry\n"
            "r = load_robot('kr5_arc')\nrobot_geometry(r)\n"
            "print(r.cache_key, 'trimesh' in sys.modules, 'yourdfpy' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "XDG_CACHE_HOME": str(xdg.parent.parent)},
                         check=True)
    key, trimesh, yourdfpy = out.stdout.split()
    assert (trimesh, yourdfpy) == ("False", "False")
    assert (xdg / f"{key}.npz").is_file()


def _copy_kr5(folder: Path) -> Path:
    shutil.copytree(KR5_DIR, folder)
    return folder / "kr5_arc.urdf"


def test_a_changed_mesh_misses_the_cache(xdg: Path, tmp_path: Path) -> None:
    import trimesh

    urdf = _copy_kr5(tmp_path / "kr5")
    before = fresh(urdf)
    stl = urdf.parent / "meshes" / "collision" / "link_3.stl"
    mesh = trimesh.load(str(stl), force="mesh", process=False)
    mesh.apply_scale(1.1)        # the same file name and size, other numbers
    mesh.export(str(stl))
    after = fresh(urdf)
    assert after.cache_key != before.cache_key
    assert len(list(xdg.glob("*.npz"))) == 2
    geometry = after.memo[MEMO_KEY]
    assert isinstance(geometry, RobotGeometry)
    np.testing.assert_allclose(geometry.collision["link_3"].vertices,
                               np.asarray(mesh.vertices), atol=1e-6)
    old = before.memo[MEMO_KEY]
    assert isinstance(old, RobotGeometry)
    assert not np.allclose(old.collision["link_3"].vertices,
                           geometry.collision["link_3"].vertices)
    # a changed limits file misses too
    limits = urdf.with_name("kr5_arc.limits.toml")
    limits.write_text(limits.read_text().replace("[jerk]", "# edited\n[jerk]"))
    assert fresh(urdf).cache_key not in (before.cache_key, after.cache_key)


def _cache_file(xdg: Path) -> Path:
    (path,) = [p for p in xdg.glob("*.npz") if "-" not in p.name]
    return path


@pytest.mark.parametrize("damage", ["truncated", "garbage", "pickle", "foreign key",
                                    "bad faces", "not finite"])
def test_a_damaged_or_foreign_cache_file_is_rebuilt(
        xdg: Path, monkeypatch: pytest.MonkeyPatch, damage: str) -> None:
    reference = uncached("kr5_arc", monkeypatch)
    key = fresh("kr5_arc").cache_key
    assert key is not None
    path = _cache_file(xdg)
    good = path.read_bytes()
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    if damage == "truncated":
        path.write_bytes(good[: len(good) // 2])
    elif damage == "garbage":
        path.write_bytes(b"\x00" * 1000)
    elif damage == "pickle":
        with path.open("wb") as f:
            np.save(f, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    else:
        if damage == "foreign key":   # a sound file of another description
            doc = cache._read_meta(arrays)
            doc["key"] = "0" * 64
            arrays["meta"] = cache._meta(doc)
        elif damage == "bad faces":
            arrays["collision3_f"] = arrays["collision3_f"] + 10**6
        else:
            arrays["segment_origins"] = arrays["segment_origins"] * np.nan
        np.savez(path, **arrays)  # type: ignore[arg-type]
    robot = fresh("kr5_arc")
    assert robot.cache_key == key
    assert_same_robot(robot, reference)
    assert_geometry_is_trimesh(robot, reference)
    assert path.read_bytes() == good           # rebuilt, as the first time


def test_a_symbolic_link_in_the_cache_is_not_followed(xdg: Path, tmp_path: Path) -> None:
    key = fresh("kr5_arc").cache_key
    path = _cache_file(xdg)
    elsewhere = tmp_path / "elsewhere.npz"
    shutil.move(path, elsewhere)
    kept = elsewhere.read_bytes()
    path.symlink_to(elsewhere)
    robot = fresh("kr5_arc")
    assert robot.cache_key == key
    assert not path.is_symlink() and path.read_bytes() == kept   # replaced, not written through
    assert elsewhere.read_bytes() == kept


def test_a_read_only_cache_folder_still_loads(xdg: Path) -> None:
    """For root, whom permission bits do not stop: a read-only bind mount in a private
    mount namespace (as tests/guidance/test_warmup.py does for the package)."""
    xdg.mkdir(parents=True)
    code = ("from hgcli.robot import load_robot\n"
            "from hgcli.robot.geometry import robot_geometry\n"
            "r = load_robot('kr5_arc')\n"
            "print(r.cache_key, len(robot_geometry(r).hulls))\n")
    cmd = [sys.executable, "-c", code]
    if os.geteuid() == 0:
        if shutil.which("unshare") is None:
            pytest.skip("root without unshare cannot make a read-only folder")
        cmd = ["unshare", "-m", "sh", "-c", 'mount --bind -o ro "$0" "$0" && exec "$@"',
               str(xdg), *cmd]
    else:
        xdg.chmod(0o555)
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=300,
                             env={**os.environ, "XDG_CACHE_HOME": str(xdg.parent.parent)})
    finally:
        xdg.chmod(0o755)
    if "mount" in out.stderr and out.returncode != 0:
        pytest.skip(f"no read-only bind mount here: {out.stderr.strip()}")
    assert out.returncode == 0, out.stderr
    key, hulls = out.stdout.split()
    assert len(key) == 64 and int(hulls) == 7
    assert list(xdg.iterdir()) == []


def test_link_spheres_are_kept_beside_the_robot(xdg: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    from hgcli.guidance.collision import link_spheres

    reference = link_spheres(uncached("kr5_arc", monkeypatch), 0.03)
    first = link_spheres(fresh("kr5_arc"), 0.03)
    (derived,) = list(xdg.glob("*-*.npz"))
    second = link_spheres(fresh("kr5_arc"), 0.03)
    for got in (first, second):
        for name in ("centers", "radii", "segment", "link"):
            np.testing.assert_array_equal(getattr(got, name), getattr(reference, name))
    derived.write_bytes(b"not a cache file")
    again = link_spheres(fresh("kr5_arc"), 0.03)
    np.testing.assert_array_equal(again.centers, reference.centers)
    assert len(link_spheres(fresh("kr5_arc"), 0.05).radii) < len(reference.radii)
