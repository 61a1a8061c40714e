//! `viewer.html` in a real browser: headless Chromium loads it with no script error, draws
//! something (not a blank canvas), and a step of the timeline changes the picture. Chromium is
//! found as `POSEFUSE_CHROMIUM`, else `chromium` or `chromium-browser` on the PATH; without it
//! the test is skipped, unless `POSEFUSE_REQUIRE_BROWSER=1` (as `.ci/run` sets, having
//! installed Debian's chromium), which makes a missing browser a failure.

mod common;

use common::*;
use posefuse::crf::Factors;
use posefuse::output::export::{Reconstructed, write_all};
use posefuse::output::outputs::Outputs;
use std::path::{Path, PathBuf};
use std::process::Command;

fn chromium() -> Option<PathBuf> {
    let candidates = std::env::var_os("POSEFUSE_CHROMIUM").map(PathBuf::from).into_iter().chain(["chromium", "chromium-browser"].map(PathBuf::from));
    for c in candidates {
        if Command::new(&c).arg("--version").output().is_ok_and(|o| o.status.success()) {
            return Some(c);
        }
    }
    if std::env::var("POSEFUSE_REQUIRE_BROWSER").is_ok_and(|v| v == "1") {
        panic!("POSEFUSE_REQUIRE_BROWSER=1 but no Chromium was found (POSEFUSE_CHROMIUM, chromium, chromium-browser)");
    }
    eprintln!("skipping the browser test: no Chromium (set POSEFUSE_CHROMIUM or install chromium)");
    None
}

/// Chromium headless on `url` with `what` (`--screenshot=...` or `--dump-dom`): its stdout
/// and stderr. The flags keep it off the network (a closed machine refuses its connections).
fn headless(browser: &Path, profile: &Path, url: &str, what: &str) -> (String, String) {
    let out = Command::new(browser)
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--hide-scrollbars"])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(["--window-size=900,600", "--virtual-time-budget=3000", "--enable-logging=stderr", "--v=0", what, url])
        .output()
        .expect("chromium runs");
    assert!(out.status.success(), "chromium failed on {url}: {}", String::from_utf8_lossy(&out.stderr));
    (String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn the_viewer_plays_in_headless_chromium() {
    let Some(browser) = chromium() else { return };
    let scene = small_scene(12, 3);
    let cfg = config(Factors::All, 16);
    let rec = run_cpu(&scene, &cfg);
    let dir = std::env::temp_dir().join(format!("posefuse-viewer-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let up = posefuse::output::up::resolve(Default::default(), &rec.poses);
    assert_eq!(up.name, "+z", "the synthetic world is z up");
    let mut out = Outputs::new(&Default::default());
    out.own(&dir).unwrap();
    let what = Reconstructed { poses: &rec.poses, evidence: None, cfg: &cfg, fps: scene.fps, up: Some(&up), cameras: &scene.cameras };
    write_all(&mut out, &dir, None, "html".parse().unwrap(), &what).unwrap();
    out.commit().unwrap();
    let page = dir.join("viewer.html");
    let url = |i: usize| format!("file://{}#index={i}", page.display());

    // Loaded with no script error: the page marks itself done, and no uncaught error is logged.
    let (dom, log) = headless(&browser, &dir.join("profile-dom"), &url(5), "--dump-dom");
    assert!(dom.contains("data-status=\"ok\"") && !dom.contains("data-error"), "the page did not finish: {dom}");
    let frame5 = rec.poses.iter().map(|p| p.frame).min().unwrap() + 5;
    assert!(dom.contains(&format!("data-frame=\"{frame5}\"")), "#index=5 opens the sixth frame");
    assert!(!log.contains("Uncaught"), "a script error: {log}");

    let shot = |i: usize| {
        let png = dir.join(format!("shot{i}.png"));
        headless(&browser, &dir.join(format!("profile-{i}")), &url(i), &format!("--screenshot={}", png.display()));
        image::open(&png).expect("a screenshot").to_rgb8()
    };
    let (a, b) = (shot(0), shot(11));
    assert_eq!(a.dimensions(), b.dimensions());
    // Not blank: the people's colours are on the canvas (the background is near-black grey).
    let coloured = |img: &image::RgbImage| img.pixels().filter(|p| p.0.iter().max().unwrap() - p.0.iter().min().unwrap() > 80).count();
    let (ca, cb) = (coloured(&a), coloured(&b));
    assert!(ca > 500 && cb > 500, "coloured pixels {ca}, {cb}: the skeletons are not drawn");
    // Stepping the timeline moves the people: the pictures differ beyond the frame label.
    let changed = a.pixels().zip(b.pixels()).filter(|(p, q)| p != q).count();
    assert!(changed > 500, "{changed} pixels changed between the first and the last frame");
    std::fs::remove_dir_all(&dir).unwrap();
}
