//! Round trips through the formats users bring: a synthetic scene's cameras written as a
//! Calib.toml and its 2D detections written as OpenPose JSON (BODY_25, COCO-18, BlazePose 33)
//! and MMPose predictions (COCO-17, nested and flat keypoints) read back to the same
//! projections and the same reconstruction whatever the format; EasyMocap's intri/extri.yml.

mod common;

use common::*;
use posefuse::model::body::{HEAD_TOP, L_SHOULDER, R_SHOULDER};
use posefuse::crf::Factors;
use posefuse::input::{calib_toml, calibration};
use serde_json::json;
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("posefuse-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[derive(Clone, Copy)]
enum Style {
    OpenPose,
    MmposeNested,
    MmposeFlat,
}

/// A format: its name, keypoint count, source keypoint of joints 0..11 (the formats' own
/// published orders, written out here independently of the reader), neck keypoint if any,
/// the ears, and how a frame file is laid out.
struct Format {
    name: &'static str,
    count: usize,
    limbs: [usize; 12],
    neck: Option<usize>,
    ears: [usize; 2],
    style: Style,
}

const FORMATS: [Format; 5] = [
    Format { name: "body25", count: 25, limbs: [11, 10, 9, 12, 13, 14, 4, 3, 2, 5, 6, 7], neck: Some(1), ears: [17, 18], style: Style::OpenPose },
    Format { name: "coco18", count: 18, limbs: [10, 9, 8, 11, 12, 13, 4, 3, 2, 5, 6, 7], neck: Some(1), ears: [16, 17], style: Style::OpenPose },
    Format { name: "blazepose", count: 33, limbs: [28, 26, 24, 23, 25, 27, 16, 14, 12, 11, 13, 15], neck: None, ears: [8, 7], style: Style::OpenPose },
    Format { name: "coco17", count: 17, limbs: [16, 14, 12, 11, 13, 15, 10, 8, 6, 5, 7, 9], neck: None, ears: [4, 3], style: Style::MmposeNested },
    Format { name: "coco17flat", count: 17, limbs: [16, 14, 12, 11, 13, 15, 10, 8, 6, 5, 7, 9], neck: None, ears: [4, 3], style: Style::MmposeFlat },
];

fn write_detections(dir: &Path, scene: &posefuse::Scene, f: &Format) {
    for (c, per_frame) in scene.detections.iter().enumerate() {
        let cdir = dir.join(format!("cam{:02}_json", c + 1));
        std::fs::create_dir_all(&cdir).unwrap();
        for (t, dets) in per_frame.iter().enumerate() {
            let people: Vec<Vec<[f32; 3]>> = dets
                .iter()
                .map(|d| {
                    let mut kp = vec![[0.0f32; 3]; f.count];
                    for (j, &s) in f.limbs.iter().enumerate() {
                        kp[s] = d.joints[j];
                    }
                    if let Some(n) = f.neck {
                        // The formats without a neck read it as the shoulders' midpoint: write
                        // that, so that every format carries the same evidence.
                        let (r, l) = (d.joints[R_SHOULDER], d.joints[L_SHOULDER]);
                        if r[2] >= 0.3 && l[2] >= 0.3 {
                            kp[n] = [(r[0] + l[0]) / 2.0, (r[1] + l[1]) / 2.0, r[2].min(l[2])];
                        }
                    }
                    kp[f.ears[0]] = d.joints[HEAD_TOP];
                    kp[f.ears[1]] = d.joints[HEAD_TOP];
                    kp
                })
                .collect();
            let body = match f.style {
                Style::OpenPose => json!({"version": 1.3, "people": people.iter().map(|kp| json!({"person_id": [-1], "pose_keypoints_2d": kp.concat()})).collect::<Vec<_>>()}),
                Style::MmposeNested => serde_json::Value::Array(
                    people
                        .iter()
                        .map(|kp| {
                            let xy: Vec<[f32; 2]> = kp.iter().map(|k| [k[0], k[1]]).collect();
                            let scores: Vec<f32> = kp.iter().map(|k| k[2]).collect();
                            json!({"keypoints": xy, "keypoint_scores": scores, "bbox": [[0, 0, 1, 1]], "bbox_score": 1.0})
                        })
                        .collect(),
                ),
                Style::MmposeFlat => serde_json::Value::Array(people.iter().map(|kp| json!({"image_id": t, "category_id": 1, "keypoints": kp.concat(), "score": 1.0})).collect()),
            };
            std::fs::write(cdir.join(format!("cam{:02}_{t:012}_keypoints.json", c + 1)), body.to_string()).unwrap();
        }
    }
}

/// Every point of a grid that some camera sees projects to the same pixel (to `tol`) with the
/// cameras read back; returns how many projections were compared.
fn same_projections(a: &[posefuse::model::camera::Camera], b: &[posefuse::model::camera::Camera], tol: f64) -> usize {
    assert_eq!(a.len(), b.len());
    let mut seen = 0;
    for (a, b) in a.iter().zip(b) {
        assert_eq!((&a.name, a.width, a.height, a.dist), (&b.name, b.width, b.height, b.dist));
        for i in 0..216 {
            let p = glam::DVec3::new(-2.5 + (i % 6) as f64, -2.5 + (i / 6 % 6) as f64, 0.35 * (i / 36) as f64);
            match (a.project(p), b.project(p)) {
                (Some(u), Some(v)) => {
                    assert!((u - v).length() < tol, "{}: {p} -> {u} vs {v}", a.name);
                    seen += 1;
                }
                (u, v) => assert_eq!(u.is_some(), v.is_some()),
            }
        }
    }
    seen
}

fn distorted_cameras() -> Vec<posefuse::model::camera::Camera> {
    let mut scene = small_scene(2, 5);
    // Real lenses: distortion on every camera, all five coefficients.
    for (i, c) in scene.cameras.iter_mut().enumerate() {
        c.dist = [-0.21 + 0.01 * i as f64, 0.08, 0.0012, -0.0007, -0.015];
    }
    scene.cameras
}

#[test]
fn easymocap_yml_reproduces_the_projections_and_reads_what_easymocap_writes() {
    let cams = distorted_cameras();
    let dir = tmp("easymocap");
    let (intri, extri) = posefuse::input::opencv_yml::to_strings(&cams);
    std::fs::write(dir.join("intri.yml"), &intri).unwrap();
    std::fs::write(dir.join("extri.yml"), &extri).unwrap();
    for f in ["intri.yml", "extri.yml"] {
        let back = calibration::read(&dir.join(f), None).unwrap();
        assert!(same_projections(&cams, &back, 1e-6) > 300);
    }
    // As older EasyMocap writes them: inline names, Rodrigues only, data over two lines, no
    // image size (taken as twice the principal point).
    let intri = "%YAML:1.0\n---\nnames: [ \"01\" ]\nK_01: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1000., 0., 640.,\n       0., 1000., 360., 0., 0., 1. ]\ndist_01: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n   data: [ -0.1, 0.01, 0., 0., 0. ]\n";
    let extri = "%YAML:1.0\n---\nnames:\n   - \"01\"\nR_01: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ 0., 0., 0. ]\nT_01: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ 0., 0., 5. ]\n";
    std::fs::write(dir.join("intri.yml"), intri).unwrap();
    std::fs::write(dir.join("extri.yml"), extri).unwrap();
    let c = &calibration::read(&dir.join("intri.yml"), None).unwrap()[0];
    assert_eq!((c.width, c.height, c.fx, c.cx, c.dist[0], c.translation[2]), (1280, 720, 1000.0, 640.0, -0.1, 5.0));
    let p = c.project(glam::DVec3::ZERO).unwrap();
    assert!((p.x - 640.0).abs() < 1e-9 && (p.y - 360.0).abs() < 1e-9);
    // Corrupted variants name the file and what is wrong.
    let cases = [
        (intri.replace("names: [ \"01\" ]\n", ""), "intri.yml", "no `names` list"),
        (intri.replace("1000., 0., 640.,", "1000., 0., .nan,"), "intri.yml", "K_01: data holds a value that is not a finite number"),
        (intri.replace("rows: 3\n   cols: 3", "rows: 2\n   cols: 3"), "intri.yml", "K_01: 2 x 3 matrix with 9 values"),
        (intri.replace("dist_01", "distortion_01"), "intri.yml", "camera 01: no dist_01"),
        (intri.replace(" 0., 0., 1. ]", " 0., 0., 1."), "intri.yml", "K_01: data is not closed"),
    ];
    for (body, file, expect) in cases {
        std::fs::write(dir.join("intri.yml"), body).unwrap();
        let err = calibration::read(&dir.join("extri.yml"), None).unwrap_err().to_string();
        assert!(err.contains(file) && err.contains(expect), "{err}");
    }
    std::fs::write(dir.join("intri.yml"), intri).unwrap();
    std::fs::write(dir.join("extri.yml"), extri.replace("T_01", "X_01")).unwrap();
    let err = calibration::read(&dir.join("extri.yml"), None).unwrap_err().to_string();
    assert!(err.contains("extri.yml") && err.contains("camera 01: no T_01"), "{err}");
}

/// Anipose writes its calibration in the board's unit, often millimetres: detected from how
/// far the cameras stand and converted, so the same cameras give the same projections.
#[test]
fn calibrations_in_millimetres_are_recognised() {
    let cams = distorted_cameras();
    let mut mm = cams.clone();
    for c in &mut mm {
        c.translation = c.translation.map(|t| t * 1000.0);
    }
    let dir = tmp("calib-mm");
    std::fs::write(dir.join("Calib.toml"), calib_toml::to_string(&mm)).unwrap();
    let back = calibration::read(&dir.join("Calib.toml"), None).unwrap();
    assert!(same_projections(&cams, &back, 1e-6) > 300);
    let (intri, extri) = posefuse::input::opencv_yml::to_strings(&mm);
    std::fs::write(dir.join("intri.yml"), intri).unwrap();
    std::fs::write(dir.join("extri.yml"), extri).unwrap();
    let back = calibration::read(&dir.join("intri.yml"), None).unwrap();
    assert!(same_projections(&cams, &back, 1e-6) > 300);
}

#[test]
fn voxelpose_json_reproduces_the_projections_distortion_included() {
    let mut cams = distorted_cameras();
    for (i, c) in cams.iter_mut().enumerate() {
        c.name = format!("cam{i}"); // the layout names cameras by their ids
    }
    let dir = tmp("voxelpose");
    std::fs::write(dir.join("calibration.json"), posefuse::input::voxelpose::to_string(&cams)).unwrap();
    let back = calibration::read(&dir.join("calibration.json"), Some((cams[0].width, cams[0].height))).unwrap();
    assert!(same_projections(&cams, &back, 1e-6) > 300);
}

#[test]
fn calib_toml_reproduces_the_projections_distortion_included() {
    let cams = distorted_cameras();
    let dir = tmp("calib-toml");
    std::fs::write(dir.join("Calib.toml"), calib_toml::to_string(&cams)).unwrap();
    let back = calibration::read(&dir.join("Calib.toml"), None).unwrap();
    let seen = same_projections(&cams, &back, 1e-6);
    assert!(seen > 300, "{seen} points in view");
}

/// A fresh folder `name` holding the scene's cameras as `Calib.toml`; returns it and the file.
fn with_calibration(name: &str, scene: &posefuse::Scene) -> (PathBuf, PathBuf) {
    let root = tmp(name);
    let calib = root.join("Calib.toml");
    std::fs::write(&calib, calib_toml::to_string(&scene.cameras)).unwrap();
    (root, calib)
}

/// A recording of `frames` frames of a small scene in `name`: the scene, the folder, its
/// Calib.toml and its detections in format `f` (`json/`).
fn recording(name: &str, frames: usize, f: &Format) -> (posefuse::Scene, PathBuf, PathBuf, PathBuf) {
    let scene = small_scene(frames, 3);
    let (root, calib) = with_calibration(name, &scene);
    let det = root.join("json");
    write_detections(&det, &scene, f);
    (scene, root, calib, det)
}

#[test]
fn every_keypoint_format_reads_back_to_the_same_reconstruction() {
    let scene = small_scene(6, 3);
    let (root, calib) = with_calibration("keypoint-formats", &scene);
    let cfg = config(Factors::All, 16);
    let mut results = Vec::new();
    for f in &FORMATS {
        let dir = root.join(f.name);
        write_detections(&dir, &scene, f);
        let s = posefuse::input::datasets::keypoint_scene(&calib, &dir, 25.0, 4.0, 6.0).unwrap();
        assert_eq!((s.cameras.len(), s.frames), (scene.cameras.len(), scene.frames), "{}", f.name);
        // The limbs come back as written (where their score passes the reader's 0.3).
        for (c, per_frame) in s.detections.iter().enumerate() {
            for (t, dets) in per_frame.iter().enumerate() {
                let orig: Vec<_> = scene.detections[c][t].iter().filter(|d| d.joints.iter().filter(|j| j[2] >= 0.3).count() >= 4).collect();
                assert_eq!(dets.len(), orig.len(), "{}: camera {c}, frame {t}", f.name);
                for (d, o) in dets.iter().zip(orig) {
                    for j in 0..12 {
                        if o.joints[j][2] >= 0.3 {
                            assert_eq!(d.joints[j], o.joints[j], "{}: camera {c}, frame {t}, joint {j}", f.name);
                        }
                    }
                }
            }
        }
        results.push((f.name, s.detections.clone(), run_cpu(&s, &cfg).poses));
    }
    let (first, dets, poses) = &results[0];
    assert!(!poses.is_empty());
    for (name, d, p) in &results[1..] {
        assert_eq!(d, dets, "{name} vs {first}: detections");
        assert_eq!(p, poses, "{name} vs {first}: reconstruction");
    }
}

#[test]
fn malformed_keypoint_files_name_the_file_and_the_person() {
    let (_, _, calib, dir) = recording("keypoint-bad", 3, &FORMATS[3]);
    let file = dir.join("cam02_json/cam02_000000000001_keypoints.json");
    let good = std::fs::read_to_string(&file).unwrap();
    let cases = [
        (good[..good.len() / 2].to_string(), "invalid JSON"),
        (r#"[{"keypoints": [[1, 2], [3, 4]], "keypoint_scores": [0.9]}]"#.to_string(), "instance 0: 2 keypoints but 1 keypoint_scores"),
        (r#"[{"keypoints": [[1, 2]], "keypoint_scores": [0.9]}]"#.to_string(), "person 0: 3 keypoint numbers"),
        (r#"[{"keypoints": "many"}]"#.to_string(), "instance 0: keypoints is neither"),
        (r#"{"people": [{"pose_keypoints_2d": "x"}]}"#.to_string(), "invalid OpenPose JSON"),
        (format!("{{\"people\": [{{\"pose_keypoints_2d\": [{}]}}]}}", vec!["null"; 75].join(",")), "invalid OpenPose JSON"),
    ];
    for (body, expect) in cases {
        std::fs::write(&file, body).unwrap();
        let err = posefuse::input::datasets::keypoint_scene(&calib, &dir, 25.0, 4.0, 6.0).err().expect("an error").to_string();
        assert!(err.contains("cam02_000000000001_keypoints.json") && err.contains(expect), "{err}");
    }
    // A missing frame is read as no person there, and the rest still reconstructs.
    std::fs::remove_file(&file).unwrap();
    let s = posefuse::input::datasets::keypoint_scene(&calib, &dir, 25.0, 4.0, 6.0).unwrap();
    assert!(s.detections[1][1].is_empty());
    // A camera more than the calibration has.
    std::fs::create_dir_all(dir.join("cam09_json")).unwrap();
    std::fs::write(dir.join("cam09_json/cam09_000000000000_keypoints.json"), "[]").unwrap();
    let err = posefuse::input::datasets::keypoint_scene(&calib, &dir, 25.0, 4.0, 6.0).err().unwrap().to_string();
    assert!(err.contains("4 camera folders") && err.contains("3 cameras"), "{err}");
}

/// OpenPose `--write_heatmaps` PNGs next to the `--write_json` folder of the same run: the
/// synthetic scene's own heat maps written as BODY_25 part maps (plus background) side by
/// side, 8-bit. Read back raw, every part's map is the original quantised to 1/255 (top_head
/// is the head rule's keypoint, not a part); the reconstruction on them, raw or as their
/// modes, is as good as on the in-memory scene.
#[test]
fn openpose_heatmap_pngs_feed_the_data_term() {
    let (scene, root, calib, det) = recording("heatmap-pngs", 6, &FORMATS[0]);
    write_heat_pngs(&root, &scene, None);
    let open = |raw: bool| posefuse::input::datasets::keypoint_scene_with_heatmaps(&calib, &det, &posefuse::input::datasets::Maps::Pngs(root.join("heat"), raw), 25.0, 4.0, 6.0, None).unwrap();
    let s = open(true);
    let heat = s.heat_chunk(0, s.frames).unwrap();
    for c in 0..scene.cameras.len() {
        assert_eq!((heat.layouts[c].width, heat.layouts[c].height), (scene.layouts[c].width, scene.layouts[c].height));
        for f in 0..scene.frames {
            for j in (0..14).filter(|&j| j != HEAD_TOP) {
                let (a, b) = (heat.map(f, c, j), scene.maps().unwrap().map(f, c, j));
                assert!(a.iter().zip(b).all(|(x, y)| (x - (y.clamp(0.0, 1.0) * 255.0).round() / 255.0).abs() < 1e-6), "camera {c}, frame {f}, joint {j}");
            }
        }
    }
    let cfg = config(Factors::All, 16);
    let gt = scene.gt.as_ref().unwrap();
    let in_memory = posefuse::eval::evaluate(gt, &run_cpu(&scene, &cfg).poses, None, None);
    for (what, s) in [("raw", s), ("modes", open(false))] {
        let from_png = posefuse::eval::evaluate(gt, &run_cpu(&s, &cfg).poses, None, None);
        eprintln!("{what}: PCP {:.2} vs {:.2}, MPJPE {:.1} vs {:.1} mm", from_png.mean_endpoint_average, in_memory.mean_endpoint_average, from_png.mpjpe_m * 1e3, in_memory.mpjpe_m * 1e3);
        assert!(from_png.mean_endpoint_average >= in_memory.mean_endpoint_average - 2.0, "{what}");
        assert!(from_png.mpjpe_m <= in_memory.mpjpe_m + 0.005, "{what}");
    }
    // One PNG of another size, then a camera whose PNGs hold no whole number of maps of its
    // aspect: refused when the folder is read, naming the file.
    let read = || posefuse::input::datasets::keypoint_scene_with_heatmaps(&calib, &det, &posefuse::input::datasets::Maps::Pngs(root.join("heat"), false), 25.0, 4.0, 6.0, None).err().expect("an error").to_string();
    let frame = |f: usize| root.join(format!("heat/cam01/cam01_{f:012}_pose_heatmaps.png"));
    image::GrayImage::new(101, 7).save(frame(2)).unwrap();
    let err = read();
    assert!(err.contains("cam01_000000000002_pose_heatmaps.png") && err.contains("101 x 7 px"), "{err}");
    for f in 0..scene.frames {
        image::GrayImage::new(101, 7).save(frame(f)).unwrap();
    }
    let err = read();
    assert!(err.contains("pose_heatmaps.png") && err.contains("maps side by side"), "{err}");
    // A header that claims 888,900 x 20,000 px: refused from the header, before any decoding
    // would allocate for it.
    std::fs::write(frame(1), png_header_only(888_900, 20_000)).unwrap();
    let err = read();
    assert!(err.contains("cam01_000000000001_pose_heatmaps.png") && err.contains("888900 x 20000 px"), "{err}");
}

/// The scene's maps as OpenPose BODY_25 heat-map PNGs in `root/heat/camNN`; camera `blank`'s
/// all zero.
fn write_heat_pngs(root: &Path, scene: &posefuse::Scene, blank: Option<usize>) {
    let body25 = &FORMATS[0];
    for c in 0..scene.cameras.len() {
        let l = scene.layouts[c];
        let dir = root.join(format!("heat/cam{:02}", c + 1));
        std::fs::create_dir_all(&dir).unwrap();
        for f in 0..scene.frames {
            let mut img = image::GrayImage::new(26 * l.width, l.height);
            let mut part_of = vec![None; 26];
            for (j, &p) in body25.limbs.iter().enumerate() {
                part_of[p] = Some(j);
            }
            part_of[1] = Some(posefuse::model::body::NECK);
            part_of[17] = Some(HEAD_TOP);
            part_of[18] = Some(HEAD_TOP);
            for (p, joint) in part_of.iter().enumerate() {
                let Some(j) = joint else { continue };
                let map = scene.maps().unwrap().map(f, c, *j);
                for y in 0..l.height {
                    for x in 0..l.width {
                        let v = if blank == Some(c) { 0 } else { (map[(y * l.width + x) as usize].clamp(0.0, 1.0) * 255.0).round() as u8 };
                        img.put_pixel(p as u32 * l.width + x, y, image::Luma([v]));
                    }
                }
            }
            img.save(dir.join(format!("cam{:02}_{f:012}_pose_heatmaps.png", c + 1))).unwrap();
        }
    }
}

/// A camera whose heat maps are empty where its keypoints are does not count as a view: the
/// joints lose its confidence, and its maps are left out of their data term.
#[test]
fn empty_heat_maps_are_not_views() {
    let (scene, root, calib, det) = recording("empty-heatmaps", 6, &FORMATS[0]);
    let cfg = config(Factors::All, 16);
    let views_and_confidence = |blank: Option<usize>| {
        write_heat_pngs(&root, &scene, blank);
        let s = posefuse::input::datasets::keypoint_scene_with_heatmaps(&calib, &det, &posefuse::input::datasets::Maps::Pngs(root.join("heat"), false), 25.0, 4.0, 6.0, None).unwrap();
        let poses = run_cpu(&s, &cfg).poses;
        let most = poses.iter().flat_map(|p| p.views).max().unwrap();
        let confidence = poses.iter().flat_map(|p| p.joints.iter().map(|j| j[3] as f64)).sum::<f64>() / (14 * poses.len()) as f64;
        (most, confidence)
    };
    let (all_views, all_conf) = views_and_confidence(None);
    let (blank_views, blank_conf) = views_and_confidence(Some(0));
    assert_eq!(all_views as usize, scene.cameras.len());
    assert!(blank_views as usize <= scene.cameras.len() - 1, "{blank_views} views with camera 0's maps empty");
    assert!(blank_conf < all_conf, "confidence {blank_conf:.3} with camera 0 empty, {all_conf:.3} with it");
}

/// A PNG header (8-bit grey, `w` x `h`) with no pixels in its data, CRCs right.
fn png_header_only(w: u32, h: u32) -> Vec<u8> {
    let crc = |bytes: &[u8]| {
        let mut c = 0xffff_ffffu32;
        for &b in bytes {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 { 0xedb8_8320 ^ (c >> 1) } else { c >> 1 };
            }
        }
        !c
    };
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend(w.to_be_bytes());
    ihdr.extend(h.to_be_bytes());
    ihdr.extend([8, 0, 0, 0, 0]);
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend(13u32.to_be_bytes());
    png.extend(&ihdr);
    png.extend(crc(&ihdr).to_be_bytes());
    // An IDAT of an empty zlib stream (the decoder reads the header up to the first IDAT).
    for chunk in [&b"IDAT\x78\x9c\x03\x00\x00\x00\x00\x01"[..], b"IEND"] {
        png.extend((chunk.len() as u32 - 4).to_be_bytes());
        png.extend(chunk);
        png.extend(crc(chunk).to_be_bytes());
    }
    png
}
