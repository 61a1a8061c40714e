//! CSV and TRC exports: columns, gaps and values as documented in src/output/export.rs.

mod common;

use common::*;
use posefuse::crf::Factors;
use posefuse::output::export::{Exports, Reconstructed, write_all};
use posefuse::output::outputs::{InputPaths, Outputs};
use std::path::{Path, PathBuf};

/// What the exports of `poses` are made of: a z-up world (the synthetic scenes'), 25 fps.
fn reconstructed<'a>(poses: &'a [posefuse::PoseFrame], evidence: Option<&'a [posefuse::output::export::Evidence]>, cfg: &'a posefuse::Config) -> Reconstructed<'a> {
    static Z_UP: std::sync::LazyLock<posefuse::output::up::Up> = std::sync::LazyLock::new(|| posefuse::output::up::Up::given(glam::DVec3::Z));
    Reconstructed { poses, evidence, cfg, fps: 25.0, up: Some(&Z_UP), cameras: &[] }
}

/// The exports `which` of `poses` into `dir`, committed: the files written.
fn export(dir: &Path, which: &str, poses: &[posefuse::PoseFrame], evidence: Option<&[posefuse::output::export::Evidence]>, cfg: &posefuse::Config) -> Vec<PathBuf> {
    let mut out = Outputs::new(&Default::default());
    out.own(dir).unwrap();
    write_all(&mut out, dir, None, which.parse().unwrap(), &reconstructed(poses, evidence, cfg)).unwrap();
    out.commit().unwrap()
}

/// Overlay pictures of every `every`-th frame into `dir`, committed.
fn overlay(dir: &Path, scene: &posefuse::Scene, poses: &[posefuse::PoseFrame], every: usize, images: Option<&posefuse::output::overlay::Frames>) -> posefuse::Result<Vec<PathBuf>> {
    let mut out = Outputs::new(&Default::default());
    out.own(dir)?;
    posefuse::output::overlay::write(&mut out, dir, scene, poses, every, images)?;
    out.commit()
}

#[test]
fn csv_and_trc_hold_the_poses_with_gaps_as_nan() {
    let scene = small_scene(8, 12);
    let cfg = config(Factors::Data, 16);
    let mut poses = run_cpu(&scene, &cfg).poses;
    // A gap: person 0 not reconstructed at frame 4.
    poses.retain(|p| !(p.person == 0 && p.frame == 4));
    let dir = std::env::temp_dir().join(format!("posefuse-export-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let evidence = posefuse::eval::motion::joint_evidence(&scene, &poses, 0.3);
    let written = export(&dir, "json,csv,trc", &poses, Some(&evidence), &cfg);
    let people: std::collections::BTreeSet<usize> = poses.iter().map(|p| p.person).collect();
    assert_eq!(written.len(), 2 + people.len());

    let csv = std::fs::read_to_string(dir.join("poses.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 14 * 6 + 3);
    assert_eq!(
        (header[0], header[3], header[4], header[5], header[78], header[84], header[85], header[86]),
        ("r_ankle_x", "r_ankle_error", "r_ankle_ncams", "r_ankle_score", "top_head_x", "person", "frame", "fnum")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let gap = rows.iter().find(|r| r[84] == "0" && r[85] == "4").expect("a row for the gap");
    assert!(gap[..84].iter().all(|v| *v == "NaN"));
    let i = poses.iter().position(|p| p.person == 0 && p.frame == 5).unwrap();
    let p = &poses[i];
    let row = rows.iter().find(|r| r[84] == "0" && r[85] == "5").unwrap();
    assert_eq!(row[0].parse::<f32>().unwrap(), p.joints[0][0]);
    // The evidence columns: views that saw the joint, and its reprojection error there.
    for j in 0..14 {
        let (err, n) = evidence[i][j];
        assert_eq!(row[6 * j + 4].parse::<u32>().unwrap(), n);
        if n > 0 {
            assert!((row[6 * j + 3].parse::<f32>().unwrap() - err).abs() < 0.006 && err < 200.0, "joint {j}: {} px", row[6 * j + 3]);
        } else {
            assert_eq!(row[6 * j + 3], "NaN");
        }
    }
    assert!(evidence.iter().flatten().filter(|e| e.1 >= 2).count() * 2 > evidence.len() * 14, "most joints are seen twice or more");

    let trc = std::fs::read_to_string(dir.join("person_0.trc")).unwrap();
    let lines: Vec<&str> = trc.lines().collect();
    assert!(lines[0].starts_with("PathFileType\t4\t(X/Y/Z)\tperson_0.trc"));
    let meta: Vec<&str> = lines[2].split('\t').collect();
    let frames: Vec<usize> = poses.iter().filter(|p| p.person == 0).map(|p| p.frame).collect();
    let span = frames.iter().max().unwrap() - frames.iter().min().unwrap() + 1;
    assert_eq!((meta[0], meta[2], meta[3], meta[4]), ("25.00", &*span.to_string(), "14", "m"));
    assert!(lines[3].starts_with("Frame#\tTime\tr_ankle"));
    let data: Vec<Vec<&str>> = lines[6..].iter().map(|l| l.split('\t').collect()).collect();
    assert_eq!(data.len(), span);
    let first = *frames.iter().min().unwrap();
    let r5 = &data[5 - first];
    // Y-up: X = x, Y = z, Z = -y.
    assert_eq!(r5[2].parse::<f32>().unwrap(), p.joints[0][0]);
    assert_eq!(r5[3].parse::<f32>().unwrap(), p.joints[0][2]);
    assert_eq!(r5[4].parse::<f32>().unwrap(), -p.joints[0][1]);
    assert!(data[4 - first][2..].iter().all(|v| *v == "NaN"));
    assert!("json,xml".parse::<Exports>().is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Overlays: one picture per chosen frame, every camera side by side, and each person's
/// skeleton drawn where its joints project, on the bright heat of its 2D evidence.
#[test]
fn overlays_draw_each_skeleton_on_its_heat() {
    let scene = small_scene(6, 4);
    let cfg = config(Factors::All, 16);
    let poses = run_cpu(&scene, &cfg).poses;
    let dir = std::env::temp_dir().join(format!("posefuse-overlay-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let written = overlay(&dir, &scene, &poses, 4, None).unwrap();
    let names: Vec<String> = written.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["frame_000000.png", "frame_000004.png"]);
    let frame0: Vec<&posefuse::PoseFrame> = poses.iter().filter(|p| p.frame == 0).collect();
    let img = posefuse::output::overlay::render(&scene, 0, &frame0, &[]).unwrap();
    let read = image::open(&written[0]).unwrap().to_rgb8();
    assert_eq!(read, img, "the file holds the rendered picture");
    // Every person's colour is present, and the skeleton lies on heat: the grey background
    // next to coloured pixels is brighter than the picture's average.
    let coloured = |p: &image::Rgb<u8>| p[0] != p[1] || p[1] != p[2];
    let people: std::collections::BTreeSet<[u8; 3]> = img.pixels().filter(|p| coloured(p)).map(|p| p.0).collect();
    assert!(people.len() >= frame0.len(), "{} colours for {} people", people.len(), frame0.len());
    let (mut near, mut n_near, mut all, mut n_all) = (0.0f64, 0usize, 0.0f64, 0usize);
    for (x, y, p) in img.enumerate_pixels() {
        if coloured(p) {
            continue;
        }
        all += p[0] as f64;
        n_all += 1;
        let touching = [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)].iter().any(|&(dx, dy)| {
            let (u, v) = (x as i64 + 2 * dx, y as i64 + 2 * dy);
            u >= 0 && v >= 0 && (u as u32) < img.width() && (v as u32) < img.height() && coloured(img.get_pixel(u as u32, v as u32))
        });
        if touching {
            near += p[0] as f64;
            n_near += 1;
        }
    }
    assert!(near / n_near as f64 > 2.0 * all / n_all as f64, "grey next to skeletons {} vs everywhere {}", near / n_near as f64, all / n_all as f64);
    assert!(overlay(&dir, &scene, &poses, 0, None).is_err());
    // On the user's frames: a camera's own image shows through where no skeleton is drawn.
    let frames = dir.join("frames");
    for c in 0..scene.cameras.len() {
        let cam = &scene.cameras[c];
        let shade = image::Rgb([40 * (c as u8 + 1), 200, 100]);
        std::fs::create_dir_all(frames.join(format!("cam{c}"))).unwrap();
        image::RgbImage::from_pixel(cam.width, cam.height, shade).save(frames.join(format!("cam{c}/{:06}.png", 1))).unwrap();
    }
    let images = posefuse::output::overlay::Frames::scan(&frames, scene.cameras.len(), 1).unwrap();
    let on_frames = overlay(&dir.join("on-frames"), &scene, &poses, 4, Some(&images)).unwrap();
    let pic = image::open(&on_frames[0]).unwrap().to_rgb8();
    let dimmed = image::Rgb([24u8, 120, 60]);
    assert!(pic.pixels().filter(|p| **p == dimmed).count() > 1000, "camera 0's frame, dimmed, is the background");
    assert!(posefuse::output::overlay::Frames::scan(&frames, scene.cameras.len() + 1, 1).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The PCP plot: each bar is as tall as its PCP (300 px = 100 %), in its actor's colour.
#[test]
fn pcp_plot_bars_are_as_tall_as_the_scores() {
    let scene = small_scene(6, 21);
    let cfg = config(Factors::Data, 16);
    let poses = run_cpu(&scene, &cfg).poses;
    let e = posefuse::eval::evaluate(scene.gt.as_ref().unwrap(), &poses, None, None);
    let img = posefuse::eval::plot::render(&e, "synthetic");
    let (bar, gap, left, top, plot_h) = (32u32, 24u32, 70u32, 60u32, 300u32);
    let group_w = e.actors.len() as u32 * bar + gap;
    for (k, a) in e.actors.iter().enumerate() {
        let s = &a.mean_endpoint;
        for (p, v) in [s.head, s.torso, s.upper_arm, s.forearm, s.thigh, s.shin, s.all].into_iter().enumerate() {
            let x = left + p as u32 * group_w + k as u32 * bar + bar / 2;
            let colour = *img.get_pixel(x, top + plot_h - 1);
            let height = (top..top + plot_h).filter(|&y| *img.get_pixel(x, y) == colour).count() as f64;
            assert!((height - v * 3.0).abs() <= 1.5, "actor {k}, part {p}: bar {height} px for {v} %");
        }
    }
    let dir = std::env::temp_dir().join(format!("posefuse-plot-{}", std::process::id()));
    posefuse::eval::plot::write(&dir.join("pcp.png"), &e, "synthetic").unwrap();
    assert_eq!(image::open(dir.join("pcp.png")).unwrap().to_rgb8(), img);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--min-confidence`: joints below it are gaps in every export (null coordinates in JSON with
/// the confidence kept, NaN in CSV and TRC), and poses.json reads back with them as NaN.
#[test]
fn joints_below_the_minimum_confidence_are_gaps() {
    let scene = small_scene(6, 12);
    let mut cfg = config(Factors::All, 16);
    let poses = run_cpu(&scene, &cfg).poses;
    let low = poses.iter().flat_map(|p| p.joints.iter()).filter(|j| j[3] < 0.5).count();
    assert!(low > 0, "some joints below 0.5");
    cfg.min_confidence = 0.5;
    let dir = std::env::temp_dir().join(format!("posefuse-gaps-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    export(&dir, "json,csv,trc", &poses, None, &cfg);
    let back = posefuse::output::poses_json::read(&dir.join("poses.json")).unwrap();
    let gaps: Vec<&[f32; 4]> = back.iter().flat_map(|p| p.joints.iter()).filter(|j| j[0].is_nan()).collect();
    assert_eq!(gaps.len(), low);
    assert!(gaps.iter().all(|j| j[1].is_nan() && j[2].is_nan() && j[3] < 0.5));
    let json = std::fs::read_to_string(dir.join("poses.json")).unwrap();
    assert!(json.contains("[null,null,null,"), "null coordinates");
    let csv = std::fs::read_to_string(dir.join("poses.csv")).unwrap();
    let nan_rows = csv.lines().skip(1).filter(|l| l.split(',').next() == Some("NaN")).count();
    let r_ankle_low = poses.iter().filter(|p| p.joints[0][3] < 0.5).count();
    assert_eq!(nan_rows, r_ankle_low, "r_ankle_x is NaN where its confidence is low");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A run's files land together or not at all; what an earlier run wrote and this one does not
/// is removed, and nothing else in the folder is touched.
#[test]
fn outputs_are_one_transaction() {
    let scene = small_scene(6, 8);
    let cfg = config(Factors::Data, 16);
    let poses = run_cpu(&scene, &cfg).poses;
    let people: std::collections::BTreeSet<usize> = poses.iter().map(|p| p.person).collect();
    assert!(people.len() >= 2);
    let dir = std::env::temp_dir().join(format!("posefuse-transaction-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mine = ["notes.txt", "poses.tmp-posefuse", "person_9.trc"];
    for name in mine {
        std::fs::write(dir.join(name), "the user's").unwrap();
    }
    export(&dir, "json,csv,trc", &poses, None, &cfg);
    let first_json = std::fs::read(dir.join("poses.json")).unwrap();

    // A run that fails after staging leaves the folder as it was, without temporary files.
    let listing = |d: &Path| -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        v.sort();
        v
    };
    let before = listing(&dir);
    {
        let mut out = Outputs::new(&Default::default());
        let fewer: Vec<posefuse::PoseFrame> = poses.iter().filter(|p| p.person == 0).cloned().collect();
        write_all(&mut out, &dir, None, "json,trc".parse().unwrap(), &reconstructed(&fewer, None, &cfg)).unwrap();
        // Dropped without commit: the run failed after staging.
    }
    assert_eq!(listing(&dir), before);
    assert_eq!(std::fs::read(dir.join("poses.json")).unwrap(), first_json);

    // One person and only JSON and TRC: the CSV and the other people's TRC files go, the
    // user's files stay.
    let one: Vec<posefuse::PoseFrame> = poses.iter().filter(|p| p.person == 0).cloned().collect();
    export(&dir, "json,trc", &one, None, &cfg);
    let mut expect: Vec<String> = [".posefuse-lock", ".posefuse-written", "person_0.trc", "poses.json"].iter().chain(&mine).map(|s| s.to_string()).collect();
    expect.sort();
    assert_eq!(listing(&dir), expect);
    for name in mine {
        assert_eq!(std::fs::read_to_string(dir.join(name)).unwrap(), "the user's");
    }

    // An output that is an input, or inside an input folder, is refused before anything runs.
    let input = dir.join("notes.txt");
    let out = Outputs::new(&InputPaths { files: vec![input.clone()], folders: Vec::new() });
    let e = out.check(&input, false).unwrap_err().to_string();
    assert!(e.contains("notes.txt") && e.contains("is the input"), "{e}");
    let out = Outputs::new(&InputPaths { files: Vec::new(), folders: vec![dir.clone()] });
    let e = out.check(&dir.join("sub/poses.json"), false).unwrap_err().to_string();
    assert!(e.contains("inside the input"), "{e}");
    let e = Outputs::new(&Default::default()).check(&dir.join("notes.txt"), true).unwrap_err().to_string();
    assert!(e.contains("an existing file"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// BVH: on the synthetic ground truth, whose bones keep their lengths, the file's joints are
/// the poses' (forward kinematics in `output::bvh`, checked against it by parsing the text here:
/// offsets, channels, frames); on a reconstruction, every bone's direction is kept and the
/// residual is what the lengths' variation leaves.
#[test]
fn bvh_gives_back_the_joints_its_bones_allow() {
    let scene = small_scene(30, 4);
    let gt = scene.gt.as_ref().unwrap();
    let z_up = posefuse::output::up::Up::given(glam::DVec3::Z);
    let m = z_up.to_y_up();
    let track: posefuse::output::bvh::Track = gt.frames.iter().filter_map(|f| f.actors.iter().find(|a| a.id == 0).map(|a| {
        (f.frame, a.joints_m.map(|p| {
            let q = z_up.y_up(&m, [p[0] as f32, p[1] as f32, p[2] as f32]);
            [q[0], q[1], q[2], 1.0]
        }))
    })).collect();
    let (text, r) = posefuse::output::bvh::write(&track, scene.fps).unwrap();
    assert!(r.max_m < 1e-3, "ground truth with constant bones: {r:?}");
    // The text: the hierarchy's 18 nodes, one motion line per frame with 6 + 17 x 3 values.
    let motion = text.split("MOTION\n").nth(1).unwrap();
    let mut lines = motion.lines();
    assert_eq!(lines.next().unwrap(), format!("Frames: {}", track.len()));
    assert!(lines.next().unwrap().starts_with("Frame Time: 0.04"));
    assert!(lines.all(|l| l.split(' ').filter(|v| v.parse::<f64>().is_ok_and(f64::is_finite)).count() == 6 + 17 * 3));
    assert_eq!(text.matches("CHANNELS").count(), 18);

    let cfg = config(Factors::All, 16);
    let rec = run_cpu(&scene, &cfg);
    let frames: posefuse::output::bvh::Track = rec.poses.iter().filter(|p| p.person == 0).map(|p| (p.frame, p.joints)).collect();
    let (_, r) = posefuse::output::bvh::write(&frames, scene.fps).unwrap();
    assert!(r.median_m < 0.03 && r.max_m < 0.3, "{r:?}");
}
