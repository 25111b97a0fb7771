//! Synthetic scene generator: labels against the render, geometry, determinism and the written files.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::OnceLock;

use bevheight::cli::synth::{SynthArgs, run};
use bevheight::data::height_map::{HeightMap, height_map_path};
use bevheight::data::synth::labels::{
    DairLabel, occlusion_state, projected_hull, truncation_state,
};
use bevheight::data::synth::polygon::distance_outside;
use bevheight::data::synth::raster::Buffers;
use bevheight::data::synth::writer::{
    CameraIntrinsicJson, DataInfoEntry, SplitJson, VirtualLidarToCameraJson,
};
use bevheight::data::synth::{SynthConfig, SynthScene, generate, scene_seed};
use nalgebra::{Matrix3, Point2, Vector3};

const SCENES: u64 = 10;

fn config() -> SynthConfig {
    SynthConfig {
        width: 480,
        height: 270,
        ..SynthConfig::default()
    }
}

fn scenes() -> &'static [SynthScene] {
    static SCENES_CELL: OnceLock<Vec<SynthScene>> = OnceLock::new();
    SCENES_CELL.get_or_init(|| {
        (0..SCENES)
            .map(|i| generate(&config(), scene_seed(42, i)))
            .collect()
    })
}

/// Pixels per object id, counted straight from the id buffer.
fn pixels_by_id(buf: &Buffers) -> BTreeMap<u32, Vec<(u32, u32)>> {
    let mut m: BTreeMap<u32, Vec<(u32, u32)>> = BTreeMap::new();
    for (i, &id) in buf.ids.iter().enumerate() {
        if id != 0 {
            m.entry(id)
                .or_default()
                .push(((i % buf.width) as u32, (i / buf.width) as u32));
        }
    }
    m
}

#[test]
fn projected_3d_boxes_enclose_their_visible_pixels() {
    let mut checked = 0;
    for s in scenes() {
        for (id, px) in pixels_by_id(&s.buffers) {
            let obj = &s.objects[id as usize - 1];
            let hull = projected_hull(&s.camera, obj);
            for &(x, y) in &px {
                let p = Point2::new(f64::from(x) + 0.5, f64::from(y) + 0.5);
                let d = distance_outside(&hull, &p);
                assert!(
                    d <= 1.0,
                    "pixel ({x},{y}) of object {id} is {d:.2} px outside its box"
                );
                checked += 1;
            }
        }
    }
    assert!(
        checked > 1000,
        "too few object pixels to mean anything: {checked}"
    );
}

/// The height map's 3D point of every object pixel (the pixel ray lifted to the stored height)
/// lies in that object's labelled box; the road and everything else is at or above z = 0, and
/// most of the image is road at height 0.
#[test]
fn surface_heights_put_object_pixels_inside_their_boxes() {
    let (mut inside, mut road) = (0usize, 0usize);
    for s in scenes() {
        let heights = s.buffers.surface_heights(&s.camera);
        let w = s.buffers.width;
        for (i, &h) in heights.iter().enumerate() {
            let id = s.buffers.ids[i];
            if !h.is_finite() {
                assert!(
                    s.buffers.depth[i].is_infinite(),
                    "pixel {i}: drawn but no height"
                );
                continue;
            }
            assert!(h > -1e-3, "pixel {i}: height {h} below the road");
            if id == 0 {
                road += usize::from(h.abs() < 1e-3);
                continue;
            }
            let (u, v) = ((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
            let (p, depth) = s.camera.lift_to_plane(u, v, f64::from(h)).unwrap();
            assert!(
                (depth - f64::from(s.buffers.depth[i])).abs() < 1e-3 * depth.max(1.0),
                "pixel {i}: lifting to its height misses its depth"
            );
            let obj = &s.objects[id as usize - 1];
            let (sn, cs) = obj.yaw.sin_cos();
            let (dx, dy) = (p.x - obj.centre.x, p.y - obj.centre.y);
            let (lx, ly) = (cs * dx + sn * dy, -sn * dx + cs * dy);
            let tol = 0.02;
            assert!(
                lx.abs() <= obj.dims.l / 2.0 + tol
                    && ly.abs() <= obj.dims.w / 2.0 + tol
                    && p.z <= obj.dims.h + tol,
                "pixel {i} of object {id} at local ({lx:.3}, {ly:.3}, {:.3}) outside {:?}",
                p.z,
                obj.dims
            );
            inside += 1;
        }
    }
    assert!(inside > 1000, "too few object pixels: {inside}");
    let total = SCENES as usize * scenes()[0].buffers.width * scenes()[0].buffers.height;
    assert!(
        road > total / 4,
        "road pixels at height 0: {road} of {total}"
    );
}

#[test]
fn boxes_2d_equal_visible_mask_bounds_and_only_visible_objects_are_labelled() {
    for s in scenes() {
        let by_id = pixels_by_id(&s.buffers);
        let labelled: Vec<usize> = s.labels.iter().map(|l| l.object).collect();
        for id in by_id.keys() {
            assert!(
                labelled.contains(&(*id as usize - 1)),
                "visible object {id} has no label"
            );
        }
        for l in &s.labels {
            let px = by_id
                .get(&(l.object as u32 + 1))
                .expect("labelled object has pixels");
            let xmin = px.iter().map(|p| p.0).min().unwrap();
            let xmax = px.iter().map(|p| p.0).max().unwrap() + 1;
            let ymin = px.iter().map(|p| p.1).min().unwrap();
            let ymax = px.iter().map(|p| p.1).max().unwrap() + 1;
            let b = &l.label.box_2d;
            assert_eq!(
                [b.xmin, b.ymin, b.xmax, b.ymax],
                [xmin, ymin, xmax, ymax].map(f64::from),
                "2D box of object {}",
                l.object
            );
            assert!(b.xmax <= f64::from(s.camera.width) && b.ymax <= f64::from(s.camera.height));
        }
    }
}

#[test]
fn occlusion_states_agree_with_the_z_buffer() {
    let mut occ_seen = [0usize; 3];
    let mut trunc_seen = [0usize; 3];
    for s in scenes() {
        let by_id = pixels_by_id(&s.buffers);
        for l in &s.labels {
            let id = l.object as u32 + 1;
            let visible = by_id[&id].len();
            // The unoccluded render: this object alone in empty buffers.
            let mut solo = Buffers::new(s.buffers.width, s.buffers.height);
            for t in s.objects[l.object].triangles() {
                solo.draw(&s.camera, &t, t.colour, id);
            }
            let solo_px: Vec<usize> = (0..solo.ids.len()).filter(|&i| solo.ids[i] == id).collect();
            assert!(solo_px.len() >= visible);
            // Where the object is visible in the scene, it is the same surface as in its solo render.
            for (i, &sid) in s.buffers.ids.iter().enumerate() {
                if sid == id {
                    assert_eq!(solo.ids[i], id);
                    assert_eq!(solo.depth[i], s.buffers.depth[i]);
                }
            }
            let frac = visible as f64 / solo_px.len() as f64;
            let want = if frac > 0.8 {
                0
            } else if frac >= 0.3 {
                1
            } else {
                2
            };
            assert_eq!(
                l.label.occluded_state, want,
                "object {} visible {frac:.3}",
                l.object
            );
            assert_eq!(
                l.label.occluded_state,
                occlusion_state(l.stats.visible_fraction)
            );
            assert_eq!(
                l.label.truncated_state,
                truncation_state(l.stats.truncated_fraction)
            );
            occ_seen[usize::from(l.label.occluded_state)] += 1;
            trunc_seen[usize::from(l.label.truncated_state)] += 1;
        }
    }
    // The scenes must actually exercise every occlusion state and some truncation.
    assert!(
        occ_seen.iter().all(|&n| n > 0),
        "occlusion states seen: {occ_seen:?}"
    );
    assert!(
        trunc_seen[0] > 0 && trunc_seen[1] + trunc_seen[2] > 0,
        "truncation seen: {trunc_seen:?}"
    );
}

#[test]
fn objects_rest_on_the_road_apart_from_each_other_and_in_range() {
    let mut classes = std::collections::BTreeSet::new();
    for s in scenes() {
        let cam_c = s.camera.centre();
        for (i, o) in s.objects.iter().enumerate() {
            assert!(
                (o.centre.z - o.dims.h / 2.0).abs() < 1e-12,
                "box bottom off the road"
            );
            let tris = o.triangles();
            let zmin = tris
                .iter()
                .flat_map(|t| t.v.iter().map(|v| v.z))
                .fold(f64::INFINITY, f64::min);
            assert!(zmin.abs() < 1e-12, "object {i} floats or sinks: {zmin}");
            let d = (o.centre - cam_c).norm();
            assert!((5.0..=100.0).contains(&d), "distance {d}");
            classes.insert(o.class);
            for o2 in &s.objects[i + 1..] {
                assert!(!o.footprint().overlaps(&o2.footprint(), 0.0), "BEV overlap");
            }
        }
        for l in &s.labels {
            let loc = &l.label.location;
            assert!((loc.z - l.label.dimensions.h / 2.0).abs() < 1e-12);
        }
    }
    assert!(classes.len() >= 5, "class variety: {classes:?}");
}

#[test]
fn camera_poses_are_roadside() {
    for s in scenes() {
        let c = &s.camera;
        assert!((4.0..=10.0).contains(&c.centre().z));
        assert!((8.0..=25.0).contains(&c.pitch.to_degrees()));
        assert!(c.roll.to_degrees().abs() <= 3.0);
        // Orthonormal rotation with det +1.
        assert!((c.r * c.r.transpose() - Matrix3::identity()).norm() < 1e-10);
        assert!((c.r.determinant() - 1.0).abs() < 1e-10);
    }
}

#[test]
fn same_seed_gives_identical_scenes() {
    let a = generate(&config(), 7);
    let b = generate(&config(), 7);
    let c = generate(&config(), 8);
    assert_eq!(a.image, b.image);
    assert_eq!(a.buffers.ids, b.buffers.ids);
    assert_eq!(a.labels, b.labels);
    assert_ne!(a.image, c.image);
}

fn args(out: &Path, seed: u64) -> SynthArgs {
    SynthArgs {
        scenes: 3,
        seed,
        out: out.to_path_buf(),
        width: 320,
        height: 180,
        val_fraction: 0.34,
        min_objects: 6,
        max_objects: 20,
        jpeg_quality: 90,
        preview: false,
    }
}

fn read_tree(root: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn same_seed_gives_byte_identical_files() {
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    run(&args(a.path(), 5)).unwrap();
    run(&args(b.path(), 5)).unwrap();
    run(&args(c.path(), 6)).unwrap();
    let (ta, tb, tc) = (
        read_tree(a.path()),
        read_tree(b.path()),
        read_tree(c.path()),
    );
    assert_eq!(ta.len(), 3 * 6 + 2, "{:?}", ta.keys().collect::<Vec<_>>());
    assert_eq!(ta, tb);
    assert_ne!(ta.get("image/000000.jpg"), tc.get("image/000000.jpg"));
}

#[test]
fn written_files_parse_back_into_the_same_objects() {
    let dir = tempfile::tempdir().unwrap();
    let a = args(dir.path(), 11);
    run(&a).unwrap();
    let root = dir.path();
    let info: Vec<DataInfoEntry> =
        serde_json::from_slice(&std::fs::read(root.join("data_info.json")).unwrap()).unwrap();
    assert_eq!(info.len(), 3);
    let split: SplitJson = serde_json::from_slice(
        &std::fs::read(root.join("single-infrastructure-split-data.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(split.train.len() + split.val.len(), 3);
    assert_eq!(split.val.len(), 1);
    let cfg = a.config();
    for (i, e) in info.iter().enumerate() {
        let scene = generate(&cfg, scene_seed(a.seed, i as u64));
        let read = |p: &str| std::fs::read(root.join(p)).unwrap();
        let labels: Vec<DairLabel> = serde_json::from_slice(&read(&e.label_camera_path)).unwrap();
        let want: Vec<DairLabel> = scene.labels.iter().map(|l| l.label.clone()).collect();
        assert_eq!(labels, want);
        let lidar_labels: Vec<DairLabel> =
            serde_json::from_slice(&read(&e.label_virtuallidar_path)).unwrap();
        assert_eq!(lidar_labels, want);
        // Numbers are JSON numbers (states integers), fields named as DAIR-V2X-I.
        let raw: serde_json::Value = serde_json::from_slice(&read(&e.label_camera_path)).unwrap();
        if let Some(first) = raw.as_array().and_then(|a| a.first()) {
            for key in [
                "type",
                "occluded_state",
                "truncated_state",
                "alpha",
                "2d_box",
                "3d_dimensions",
                "3d_location",
                "rotation",
            ] {
                assert!(first.get(key).is_some(), "missing {key}");
            }
            assert!(first["truncated_state"].is_u64() && first["occluded_state"].is_u64());
            assert!(
                first["alpha"].is_f64()
                    && first["3d_location"]["x"].is_f64()
                    && first["2d_box"]["xmin"].is_f64()
            );
        }
        let k: CameraIntrinsicJson =
            serde_json::from_slice(&read(&e.calib_camera_intrinsic_path)).unwrap();
        let km = Matrix3::from_row_slice(&k.cam_k);
        assert_eq!(km, scene.camera.k);
        let ex: VirtualLidarToCameraJson =
            serde_json::from_slice(&read(&e.calib_virtuallidar_to_camera_path)).unwrap();
        let r = Matrix3::from_fn(|i, j| ex.rotation[i][j]);
        let t = Vector3::new(
            ex.translation[0][0],
            ex.translation[1][0],
            ex.translation[2][0],
        );
        assert_eq!(r, scene.camera.r);
        assert_eq!(t, scene.camera.t);
        let img = image::open(root.join(&e.image_path)).unwrap();
        assert_eq!((img.width(), img.height()), (a.width, a.height));
        let id = e
            .image_path
            .trim_start_matches("image/")
            .trim_end_matches(".jpg");
        let heights = HeightMap::read_png(&height_map_path(root, id)).unwrap();
        let want = HeightMap::from_metres(
            a.width,
            a.height,
            &scene.buffers.surface_heights(&scene.camera),
        );
        assert_eq!(heights, want, "height/{id}.png");
        // From the files alone, DAIR conventions: the label's 3D box projects around its 2D box.
        for l in &labels {
            let (c, d) = (&l.location, &l.dimensions);
            let (sn, cs) = l.rotation.sin_cos();
            let mut us = Vec::new();
            for (dx, dy, dz) in unit_corners() {
                let (lx, ly) = (dx * d.l / 2.0, dy * d.w / 2.0);
                let p = Vector3::new(
                    c.x + cs * lx - sn * ly,
                    c.y + sn * lx + cs * ly,
                    c.z + dz * d.h / 2.0,
                );
                let q = km * (r * p + t);
                us.push((q.x / q.z, q.y / q.z));
            }
            let (umin, umax) = us.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| {
                (a.0.min(p.0), a.1.max(p.0))
            });
            let (vmin, vmax) = us.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| {
                (a.0.min(p.1), a.1.max(p.1))
            });
            let b = &l.box_2d;
            assert!(
                b.xmin >= umin.max(0.0).floor() - 1.0
                    && b.xmax <= umax.min(f64::from(a.width)).ceil() + 1.0
            );
            assert!(
                b.ymin >= vmin.max(0.0).floor() - 1.0
                    && b.ymax <= vmax.min(f64::from(a.height)).ceil() + 1.0
            );
        }
    }
}

fn unit_corners() -> Vec<(f64, f64, f64)> {
    let mut out = Vec::with_capacity(8);
    for a in [-1.0, 1.0] {
        for b in [-1.0, 1.0] {
            for c in [-1.0, 1.0] {
                out.push((a, b, c));
            }
        }
    }
    out
}
