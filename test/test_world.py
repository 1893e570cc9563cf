"""Worlds: validity, determinism, ground height, terrain drivability, contents, SLAM texture."""

from __future__ import annotations

import math

import cv2
import mujoco
import numpy as np
import pytest

from vslam_weather_ros.camera import StereoRig
from vslam_weather_ros.errors import SceneError
from vslam_weather_ros.sim import world as world_mod
from vslam_weather_ros.sim.aliasing import near_duplicate_fraction, orb_descriptors
from vslam_weather_ros.sim.render import add_stereo_cameras, StereoRenderer, yaw_pitch_quat
from vslam_weather_ros.sim.world import build_world, route_pose_at, route_poses_flu, WORLDS
from vslam_weather_ros.weather import WeatherParams


def _compiled(world: str, seed: int = 3, **kw) -> tuple[world_mod.WorldSpec, mujoco.MjModel]:
    ws = build_world(world, seed=seed, **kw)
    return ws, ws.spec.compile()


def test_unknown_world_lists_valid_names() -> None:
    with pytest.raises(SceneError, match=r"unknown world 'moon'; valid worlds: urban, terrain"):
        build_world('moon', seed=0)


@pytest.mark.parametrize('world', WORLDS)
def test_same_seed_same_model_other_seed_differs(world: str) -> None:
    _, a = _compiled(world, 5)
    _, b = _compiled(world, 5)
    _, c = _compiled(world, 6)

    def fingerprint(m: mujoco.MjModel) -> bytes:
        return b''.join(np.ascontiguousarray(x).tobytes() for x in (
            m.geom_pos, m.geom_size, m.geom_quat, m.geom_matid, m.tex_data, m.hfield_data,
            m.mat_rgba, m.mesh_vert, m.mesh_normal, m.mesh_texcoord, m.mesh_face,
            m.vis.quality.numslices))

    assert fingerprint(a) == fingerprint(b)
    assert fingerprint(a) != fingerprint(c)


@pytest.mark.parametrize('world', WORLDS)
def test_visual_settings_follow_the_measured_costs(world: str) -> None:
    ws, m = _compiled(world)
    assert m.vis.quality.numslices == 12 and m.vis.quality.offsamples == 0
    assert m.vis.global_.offwidth >= 800 and m.vis.global_.offheight >= 600
    extent = m.stat.extent
    assert extent == pytest.approx(ws.extent_m)
    assert m.vis.map.znear * extent == pytest.approx(world_mod.ZNEAR_M)
    assert m.vis.map.zfar * extent == pytest.approx(world_mod.ZFAR_M)
    assert m.nlight == 1 and not m.light_castshadow[0]
    assert m.light_type[0] == mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    skybox = [i for i in range(m.ntex) if m.tex_type[i] == mujoco.mjtTexture.mjTEXTURE_SKYBOX]
    assert len(skybox) == 1
    # Geometry stays well inside the sky threshold (skybox depth >= 0.42 far).
    far_geom = np.abs(m.geom_pos[:, :2]).max() + m.geom_rbound[m.geom_type != 0].max()
    assert far_geom < world_mod.SKY_DEPTH_M


@pytest.mark.parametrize('world', WORLDS)
def test_ground_height_matches_a_mujoco_ray(world: str) -> None:
    """ground_height (NED query, up-positive answer) agrees with mj_ray onto the model."""
    ws, m = _compiled(world)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    rng = np.random.default_rng(0)
    ground = np.zeros(m.ngeom, np.uint8)
    group = np.array([1, 0, 0, 0, 0, 0], np.uint8)  # rays see group 0 only; move ground there
    for i in range(m.ngeom):
        if m.geom_contype[i]:
            m.geom_group[i] = 0
            ground[i] = 1
        else:
            m.geom_group[i] = 3
    geomid = np.zeros(1, np.int32)
    for x_ned, y_ned in rng.uniform([-150, -30], [150, 130], (25, 2)):
        h = ws.ground_height(x_ned, y_ned)
        top = np.array([x_ned, -y_ned, 500.0])
        dist = mujoco.mj_ray(m, d, top, np.array([0.0, 0.0, -1.0]), group, 1, -1, geomid)
        assert dist > 0 and ground[geomid[0]]
        assert 500.0 - dist == pytest.approx(h, abs=0.12), (x_ned, y_ned)
    assert ws.ground_height(0.0, 0.0) == pytest.approx(0.0, abs=1e-6)


def test_terrain_route_is_hilly_but_drivable() -> None:
    ws = build_world('terrain', seed=3)
    heights, slopes = [], []
    for (ax, ay), (bx, by) in ws.legs_ned:
        length = math.hypot(bx - ax, by - ay)
        s = np.linspace(0.0, 1.0, int(length) + 1)
        for lateral in (-3.0, 0.0, 3.0):  # the car need not stay on the centre line
            nx, ny = -(by - ay) / length * lateral, (bx - ax) / length * lateral
            h = np.array([ws.ground_height(ax + (bx - ax) * t + nx, ay + (by - ay) * t + ny)
                          for t in s])
            heights.append(h)
            slopes.append(np.degrees(np.arctan(np.abs(np.diff(h)) / (length / (s.size - 1)))))
    all_h = np.concatenate(heights)
    assert np.ptp(all_h) >= 15.0, f'route height range {np.ptp(all_h):.1f} m'
    assert np.concatenate(slopes).max() < 12.0


def _material_counts(ws: world_mod.WorldSpec, m: mujoco.MjModel) -> dict[str, int]:
    """Primitives per material family: those merged into meshes (``ws.contents``) and the
    plain geoms (roads, ground) of the compiled model."""
    counts: dict[str, int] = {}
    for name, centres in ws.contents.items():
        key = name.rstrip('0123456789')
        counts[key] = counts.get(key, 0) + len(centres)
    for i in range(m.ngeom):
        if m.geom_type[i] == mujoco.mjtGeom.mjGEOM_MESH:
            continue
        mat = m.geom_matid[i]
        name = m.material(mat).name if mat >= 0 else 'rgba'
        key = name.rstrip('0123456789')
        counts[key] = counts.get(key, 0) + 1
    return counts


def test_urban_has_a_suburb_and_terrain_far_fewer_objects() -> None:
    ws_u, urban = _compiled('urban')
    ws_t, terrain = _compiled('terrain')
    counts = _material_counts(ws_u, urban)
    assert counts['facade'] + counts['bungalow'] >= 40    # 40+ houses, 1 or 2 storeys
    assert counts['bungalow'] >= 5
    assert counts['gable'] == 2 * (counts['facade'] + counts['bungalow'])
    assert counts['roof'] >= 80
    assert counts['shadow'] >= 40     # contact shadows under trees and parked cars
    assert counts['road'] >= 70       # 10 m road segments, each its own piece of the atlas
    # ... and no two of the route's segments show the same piece the same way (road_pieces)
    assert counts['road'] <= 4 * 2 * world_mod.ROAD_ATLAS_COLUMNS ** 2
    assert counts['sidewalk'] >= 40   # sidewalks and garden paths
    assert counts['paint'] >= 8       # parked cars
    assert counts['fence'] >= 30
    assert counts['leaf'] >= 200      # street/garden trees and the forest ring
    assert counts['needle'] >= 80     # conifers in the forest ring
    assert counts['metal'] >= 30      # street lights and sign posts
    assert urban.geom_type.tolist().count(mujoco.mjtGeom.mjGEOM_PLANE) == 1
    objects = sum(map(len, ws_t.contents.values()))
    assert objects < sum(map(len, ws_u.contents.values())) / 4
    tcounts = _material_counts(ws_t, terrain)
    assert tcounts['rock'] >= 40 and 10 <= tcounts['leaf'] + tcounts['needle'] <= 60
    assert terrain.nhfield == 64      # 8 x 8 collision tiles (the ground is drawn as meshes)


def test_houses_line_both_sides_of_every_leg() -> None:
    ws, _ = _compiled('urban')
    pos = np.concatenate([c[:, :2] for name, c in ws.contents.items()
                          if name.startswith(('facade', 'bungalow'))])
    for (ax, ay), (bx, by) in ws.legs_ned:
        a, b = np.array([ax, -ay]), np.array([bx, -by])
        u = (b - a) / np.linalg.norm(b - a)
        rel = pos - a
        along = rel @ u
        across = rel @ np.array([-u[1], u[0]])
        near = (along > 0) & (along < np.linalg.norm(b - a)) & (np.abs(across) < 35)
        assert (across[near] > 0).sum() >= 2 and (across[near] < 0).sum() >= 2


def test_road_texture_and_material_are_the_weather_plug_in_point(monkeypatch) -> None:
    """The weather model changes roads only through _road_texture/_road_material."""
    def red_road(rng: np.random.Generator, weather: WeatherParams) -> np.ndarray:
        assert weather.road_snow == 0.5
        return np.ones((64, 64, 3), np.float32) * np.array([1.0, 0.0, 0.0])

    monkeypatch.setattr(world_mod, '_road_texture', red_road)
    monkeypatch.setattr(world_mod, '_road_material',
                        lambda weather: {'specular': 0.9, 'shininess': 0.9, 'reflectance': 0.2})
    ws = build_world('urban', seed=1, weather=WeatherParams(snow=0.5, road_snow=0.5))
    m = ws.spec.compile()
    tid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXTURE, 'road')
    adr = m.tex_adr[tid]
    texels = m.tex_data[adr:adr + 64 * 64 * 3].reshape(-1, 3)
    assert (texels == [255, 0, 0]).all()
    assert m.mat_specular[m.material('road').id] == pytest.approx(0.9)


def _orb_along_route(world: str, count: int) -> list[int]:
    rig = StereoRig.paper()
    ws = build_world(world, seed=1)
    add_stereo_cameras(ws.spec.worldbody.add_body(name='rig', mocap=True), rig)
    m = ws.spec.compile()
    d = mujoco.MjData(m)
    orb = cv2.ORB_create(nfeatures=2000)
    counts = []
    with StereoRenderer(m, rig) as renderer:
        out = None
        for pos, yaw in route_poses_flu(ws, count):
            d.mocap_pos[0] = pos
            d.mocap_quat[0] = yaw_pitch_quat(yaw)
            mujoco.mj_forward(m, d)
            out = renderer.render(d, out)
            gray = cv2.cvtColor(out.left_rgb, cv2.COLOR_RGB2GRAY)
            counts.append(len(orb.detect(gray, None)))
    return counts


def test_both_worlds_are_slam_usable_and_urban_is_richer() -> None:
    """Mean ORB keypoints per 800x600 left image along the route: >= 500 urban, >= 300
    terrain, urban > terrain (the paper's terrain is the feature-poor map)."""
    urban = _orb_along_route('urban', 5)
    terrain = _orb_along_route('terrain', 5)
    assert np.mean(urban) >= 500, urban
    assert np.mean(terrain) >= 300, terrain
    assert np.mean(urban) > np.mean(terrain), (urban, terrain)


@pytest.mark.parametrize('world', WORLDS)
def test_culling_and_lod_change_almost_no_pixels(world: str) -> None:
    """Culling drops hundreds of geoms yet the image matches the unculled render (both with
    the same LOD switching) except for sub-2-px specks; a wrong frustum test would blank
    whole objects."""
    rig = StereoRig.paper(400, 300)
    ws = build_world(world, seed=2, width=400, height=300)
    add_stereo_cameras(ws.spec.worldbody.add_body(name='rig', mocap=True), rig)
    m = ws.spec.compile()
    d = mujoco.MjData(m)
    pos, yaw = route_poses_flu(ws, 3)[1]
    d.mocap_pos[0] = pos
    d.mocap_quat[0] = yaw_pitch_quat(yaw + 0.3)
    mujoco.mj_forward(m, d)
    with StereoRenderer(m, rig) as culled, StereoRenderer(m, rig, cull=False) as full:
        a = culled.render(d)
        b = full.render(d)
        dropped = sum(culled.culled_last)
    assert dropped > (200 if world == 'urban' else 100)
    diff = np.abs(a.left_rgb.astype(int) - b.left_rgb.astype(int)).max(axis=2) > 40
    # Measured: 0.01 % in both worlds; min_px=30 instead of 2 would give 5 % / 0.7 %.
    assert diff.mean() < 0.002, f'{diff.mean():.2%} differ'
    both = np.isfinite(a.left_depth_m) & np.isfinite(b.left_depth_m)
    assert np.mean(np.isfinite(a.left_depth_m) != np.isfinite(b.left_depth_m)) < 0.005
    assert np.median(np.abs(a.left_depth_m[both] - b.left_depth_m[both])) < 0.01


@pytest.mark.parametrize('world', WORLDS)
def test_world_pairs_are_stereo_consistent(world: str) -> None:
    """On real world frames, SGBM disparity matches fx * B / depth (no view-dependent
    texture effects breaking stereo): measured median 0.09-0.19 px at 400x300."""
    rig = StereoRig.paper(400, 300)
    ws = build_world(world, seed=1, width=400, height=300)
    add_stereo_cameras(ws.spec.worldbody.add_body(name='rig', mocap=True), rig)
    m = ws.spec.compile()
    d = mujoco.MjData(m)
    pos, yaw = route_poses_flu(ws, 3)[2]
    d.mocap_pos[0] = pos
    d.mocap_quat[0] = yaw_pitch_quat(yaw)
    mujoco.mj_forward(m, d)
    with StereoRenderer(m, rig) as renderer:
        out = renderer.render(d)
    left = cv2.cvtColor(out.left_rgb, cv2.COLOR_RGB2GRAY)
    right = cv2.cvtColor(out.right_rgb, cv2.COLOR_RGB2GRAY)
    sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=64, blockSize=5, P1=200,
                                 P2=800, uniquenessRatio=10, mode=cv2.STEREO_SGBM_MODE_HH)
    disparity = sgbm.compute(left, right).astype(np.float32) / 16.0
    expected = rig.disparity_px(out.left_depth_m)
    grad = cv2.magnitude(cv2.Sobel(left, cv2.CV_32F, 1, 0), cv2.Sobel(left, cv2.CV_32F, 0, 1))
    valid = ((disparity > 0.5) & np.isfinite(expected) & (expected > 1.0) & (expected < 60)
             & (grad > 20.0))
    valid[:, :70] = False
    assert valid.sum() > 8000
    assert np.median(np.abs(disparity[valid] - expected[valid])) < 0.5


def _route_descriptors(world: str, places_m: list[float], max_depth_m: float,
                       seed: int = 1) -> dict:
    """ORB descriptors of the left view at each arc length (full image and near ground)."""
    rig = StereoRig.paper()
    ws = build_world(world, seed=seed)
    add_stereo_cameras(ws.spec.worldbody.add_body(name='rig', mocap=True), rig)
    m = ws.spec.compile()
    d = mujoco.MjData(m)
    out = {}
    with StereoRenderer(m, rig) as renderer:
        for s in places_m:
            pos, yaw = route_pose_at(ws, s)
            d.mocap_pos[0] = pos
            d.mocap_quat[0] = yaw_pitch_quat(yaw)
            mujoco.mj_forward(m, d)
            frame = renderer.render(d)
            out[s] = (orb_descriptors(frame.left_rgb),
                      orb_descriptors(frame.left_rgb, frame.left_depth_m, max_depth_m))
    return out


@pytest.mark.parametrize('world', WORLDS)
def test_distant_route_views_do_not_look_alike(world: str) -> None:
    """No perceptual aliasing: views >= 30 m apart share far fewer near-identical ORB
    descriptors (Hamming <= 32, :mod:`sim.aliasing`) than views 1 m apart.

    Measured with these 3 starts x offsets 30/40/45/60 m (seed 1; ``scripts/place_similarity``
    gives more): full image, 1 m apart: mean 0.48 urban, 0.59 terrain; >= 30 m apart: mean
    0.044 urban, 0.21 terrain (terrain really sees the same hills and ground ahead).
    Keypoints nearer than 12 m only (disjoint ground): >= 30 m apart at most 0.06 urban
    (lane markings), 0.00 terrain.  The worlds before the road atlas and the terrain regions
    fail the last check: 0.74-0.90 urban at 40 and 60 m (the 20 m road texture) and 0.46-0.54
    terrain at 45 m (the 22.5 m ground texture), where ORB-SLAM3 closed false loops.
    """
    starts = [60.0, 300.0, 540.0]
    offsets = [30.0, 40.0, 45.0, 60.0]
    places = sorted({s + o for s in starts for o in [0.0, 1.0] + offsets})
    desc = _route_descriptors(world, places, max_depth_m=12.0)
    close = [near_duplicate_fraction(desc[s][0], desc[s + 1.0][0]) for s in starts]
    far = [near_duplicate_fraction(desc[s][0], desc[s + o][0]) for s in starts for o in offsets]
    near_far = [near_duplicate_fraction(desc[s][1], desc[s + o][1])
                for s in starts for o in offsets]
    print(world, 'close', np.round(close, 3), 'far', np.round(far, 3), 'near ground far',
          np.round(near_far, 3))
    assert np.mean(close) >= 0.35, close               # the measure sees the same place
    assert np.mean(far) < 0.5 * np.mean(close), (far, close)
    assert max(near_far) <= 0.3, near_far               # no repeated ground texture


def test_no_two_stretches_of_the_suburb_road_look_alike() -> None:
    """Every pair of views >= 30 m apart on the first 300 m (every 5 m, seed 0 as the
    sequences), near ground only: none shares a third of its keypoints.

    Random road pieces drawn with replacement repeated 32 of the route's 80 segments; two
    views 40 m apart then shared 0.93 (35/75 m, where ORB-SLAM3 closed a false loop in fog in
    3 of 3 runs) and 190/220 m 0.94.  With the dealt pieces (road_pieces) and the shifted
    sidewalk slabs the largest share is 0.14 here and 0.18 over the whole route.
    """
    places = [float(s) for s in np.arange(5.0, 301.0, 5.0)]
    desc = _route_descriptors('urban', places, max_depth_m=12.0, seed=0)
    worst = max((near_duplicate_fraction(desc[a][1], desc[b][1]), a, b)
                for a in places for b in places if b - a >= 30.0)
    assert worst[0] <= 0.33, worst


def test_centre_dashes_keep_one_per_10_m_but_no_fixed_period() -> None:
    """A fixed 4 m dash every 10 m let ORB-SLAM3 close false loops in fog at 10 m multiples.

    Each 10 m still holds exactly one dash inside it (cut/reversed strips join up), but the
    spacing of dash starts varies by metres and the paint by tens of percent.
    """
    from vslam_weather_ros.sim.textures import centre_dash_mask

    v = (np.arange(8000) + 0.5) / 8000 * 200.0
    along, paint = centre_dash_mask(np.random.default_rng(3), v)
    starts = v[1:][along[1:] & ~along[:-1]]
    ends = v[:-1][along[:-1] & ~along[1:]]
    assert len(starts) == len(ends) == 20
    assert (np.floor(starts / 10.0) == np.floor(ends / 10.0)).all()  # each inside its 10 m
    assert (np.floor(starts / 10.0) == np.arange(20)).all()
    spacing = np.diff(starts)
    assert spacing.std() > 0.7 and spacing.max() - spacing.min() > 2.0, spacing
    assert 0.65 <= paint[along].min() and paint[along].max() <= 1.0
    assert paint[along].max() - paint[along].min() > 0.15


def test_field_trees_are_not_stamped_copies() -> None:
    """In fog a terrain tree is a grey silhouette; as one ellipsoid of fixed proportions
    (two shapes, scaled by height) trees 600 m apart matched in 7-8 RANSAC inliers and
    ORB-SLAM3 merged the two places (terrain_fog_50, 2026-12-21; issue 9).

    The merged meshes keep centres: each trunk's centre gives the tree's height (the trunk
    spans from 2 m under the ground to half the height), so the lowest crown piece's height
    over the ground, as a share of the tree's, is its proportion; stamped, it was 0.60 or
    0.62 on every tree and every tree had one piece.
    """
    ws, _ = _compiled('terrain', seed=0)
    trunks = ws.contents['bark']
    crowns = np.concatenate([ws.contents['needle'], ws.contents['leaf']])
    shares, pieces = [], []
    for x, y, zc in trunks:
        ground = float(ws.ground_height_flu(np.array([x]), np.array([y]))[0])
        height = 4.0 * (zc - ground + 1.0)
        mine = crowns[np.hypot(crowns[:, 0] - x, crowns[:, 1] - y) < 0.3 * height]
        assert len(mine), (x, y)
        shares.append((mine[:, 2].min() - ground) / height)
        pieces.append(len(mine))
    assert len(trunks) == 24
    assert len(set(np.round(shares, 3))) >= 20 and np.ptp(shares) > 0.1, shares
    assert len(set(pieces)) >= 3, pieces


def test_street_furniture_stands_on_no_lattice_along_the_street() -> None:
    """On their 9 m slots' centres the street lights, signs and trees of a street made views
    of it far apart one place for ORB-SLAM3 in fog (a false loop in 3 of 5 runs of
    urban_fog_75's first 1500 frames, 0 of 4 off the lattice; issue 9).

    The phase of each pole along its leg, modulo the slot, is what a lattice fixes: on the
    slot centres every phase is the same (concentration 1.0); anywhere in the middle 7 m of
    the slot it is ~0.26.
    """
    ws, _ = _compiled('urban')
    poles = ws.contents['metal'][:, :2]  # street lights (pole and arm) and sign posts
    phases = []
    for (ax, ay), (bx, by) in ws.legs_ned:
        a, b = np.array([ax, -ay]), np.array([bx, -by])
        u = (b - a) / np.linalg.norm(b - a)
        rel = poles - a
        along, across = rel @ u, rel @ np.array([-u[1], u[0]])
        mine = (along > 20) & (along < np.linalg.norm(b - a) - 20) & (np.abs(across) < 8)
        slot = world_mod.STREET_SLOT_M
        phases += list(2 * np.pi * ((along[mine] - slot / 2) % slot) / slot)
    assert len(phases) >= 30, len(phases)
    concentration = abs(np.mean(np.exp(1j * np.array(phases))))
    assert concentration < 0.5, concentration


def test_parked_cars_are_not_stamped_copies() -> None:
    """Stamped copies of one car gave ORB-SLAM3 a rigid match between two places in fog
    (urban_fog_75, frame 799: two grey cars 54 m apart); each car has its own proportions.

    The merged meshes keep only centres, so the body's height above the road (clearance plus
    half its height, both drawn) stands for the shape: on the stamped car every body was at
    0.75 m.
    """
    ws, _ = _compiled('urban')
    bodies = np.concatenate([c for name, c in ws.contents.items() if name.startswith('paint')])
    assert len(bodies) >= 8
    heights = np.round(bodies[:, 2], 3)
    assert len(set(heights)) == len(bodies) and heights.max() - heights.min() > 0.1, heights
