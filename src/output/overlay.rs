//! `--overlay DIR`: pictures to check a reconstruction by eye. One PNG per chosen frame, the
//! cameras side by side; each view shows the heat maps the method saw (all joints, the
//! strongest value per cell, grey) with the reconstructed skeletons projected onto them, one
//! colour per person, left limbs drawn thinner than right ones. A skeleton that sits on the
//! bright blobs in every view is right; one that floats beside them is not.
//!
//! With `--overlay-images DIR` the views show the user's own video frames instead (dimmed):
//! one sub-folder per camera, sorted by the last number in their names as the detection
//! folders are, one PNG or JPEG per frame with the frame number last in its name (as
//! `ffmpeg -i cam01.mp4 cam01/%06d.png` writes them, numbered from 1: `--overlay-image-start`
//! says which number is frame 0). A frame without its image falls back to the heat maps.

use crate::model::body::{BONES, LR_PAIRS, NUM_JOINTS};
use crate::error::{Error, Result};
use crate::poses::PoseFrame;
use crate::output::outputs::Outputs;
use crate::input::scene::Scene;
use glam::DVec3;
use image::{Rgb, RgbImage};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The user's video frames: per camera, frame number -> image file.
pub struct Frames {
    per_camera: Vec<BTreeMap<usize, PathBuf>>,
}

impl Frames {
    /// Scans `dir` for one sub-folder per camera; `start` is the number of frame 0's file.
    pub fn scan(dir: &Path, cameras: usize, start: usize) -> Result<Frames> {
        let folders = crate::input::camera_folders(dir, |_| true)?;
        if folders.len() != cameras {
            return Err(Error::input(dir.display(), format!("{} camera folders of images, but the calibration has {cameras} cameras", folders.len())));
        }
        let mut per_camera = Vec::new();
        for folder in folders {
            let mut frames = BTreeMap::new();
            for e in std::fs::read_dir(&folder).map_err(|e| Error::io(&folder, e))?.flatten() {
                let name = e.file_name().to_string_lossy().to_lowercase();
                if [".png", ".jpg", ".jpeg"].iter().any(|x| name.ends_with(x)) {
                    if let Some(n) = crate::input::last_number(&name).and_then(|n| n.checked_sub(start)) {
                        frames.insert(n, e.path());
                    }
                }
            }
            if frames.is_empty() {
                return Err(Error::input(folder.display(), "no numbered .png or .jpg frames"));
            }
            per_camera.push(frames);
        }
        Ok(Frames { per_camera })
    }
}

/// Height of one camera's view in the picture, pixels.
const VIEW_HEIGHT: u32 = 480;
/// One colour per person (by id), also the viewer's.
pub(crate) const PALETTE: [[u8; 3]; 8] =
    [[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48], [145, 30, 180], [70, 240, 240], [240, 50, 230]];

/// `--overlay-every`'s check, made before the run.
pub fn check_every(every: usize) -> Result<()> {
    if every == 0 {
        return Err(Error::Config("--overlay-every must be at least 1".into()));
    }
    Ok(())
}

/// Stages `frame_<n>.png` in `dir` for every `every`-th frame of the scene that has a pose
/// (`outputs::Outputs`: in place at its commit); returns how many.
pub fn write(out: &mut Outputs, dir: &Path, scene: &Scene, poses: &[PoseFrame], every: usize, images: Option<&Frames>) -> Result<usize> {
    check_every(every)?;
    let mut by_frame: BTreeMap<usize, Vec<&PoseFrame>> = BTreeMap::new();
    for p in poses {
        by_frame.entry(p.frame).or_default().push(p);
    }
    let mut written = 0;
    for (&frame, people) in by_frame.iter().filter(|(f, _)| (**f - scene.first_frame) % every == 0) {
        let backgrounds: Vec<Option<image::RgbImage>> = (0..scene.cameras.len())
            .map(|c| {
                // Images are numbered by absolute frame (the keypoint files' numbering), so a
                // --frames-range run still finds its own.
                let Some(path) = images.and_then(|f| f.per_camera[c].get(&frame)) else { return Ok(None) };
                image::open(path).map(|i| Some(i.to_rgb8())).map_err(|e| Error::input(path.display(), format!("reading the frame image: {e}")))
            })
            .collect::<Result<_>>()?;
        let picture = render(scene, frame, people, &backgrounds)?;
        let path = dir.join(format!("frame_{frame:06}.png"));
        let mut png = std::io::Cursor::new(Vec::new());
        picture.write_to(&mut png, image::ImageFormat::Png).map_err(|e| Error::input(path.display(), format!("encoding PNG: {e}")))?;
        out.stage(&path, png.get_ref())?;
        written += 1;
    }
    Ok(written)
}

/// The part of camera `c`'s image (pixels: x0, y0, x1, y1) that holds the people: their 2D
/// detections and projected skeletons with a margin, or the whole image if there are none.
fn crop(scene: &Scene, c: usize, frame: usize, projected: &[(f64, f64)]) -> [f64; 4] {
    let cam = &scene.cameras[c];
    let (w, h) = (cam.width as f64, cam.height as f64);
    let mut b = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    let mut grow = |x: f64, y: f64| {
        if x.is_finite() && y.is_finite() {
            b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
        }
    };
    for d in &scene.detections[c][frame - scene.first_frame] {
        if let Some(bb) = d.bbox() {
            grow(bb[0] as f64, bb[1] as f64);
            grow(bb[2] as f64, bb[3] as f64);
        }
    }
    projected.iter().for_each(|&(x, y)| grow(x, y));
    if !(b[2] > b[0] && b[3] > b[1]) {
        return [0.0, 0.0, w, h];
    }
    let m = 0.25 * (b[2] - b[0]).max(b[3] - b[1]);
    [(b[0] - m).max(0.0), (b[1] - m).max(0.0), (b[2] + m).min(w), (b[3] + m).min(h)]
}

/// One frame: the views side by side, each cropped to the people in it, on the camera's
/// image in `backgrounds[c]` where there is one (image pixels = calibration pixels), else on
/// its heat maps.
pub fn render(scene: &Scene, frame: usize, people: &[&PoseFrame], backgrounds: &[Option<RgbImage>]) -> Result<RgbImage> {
    let heat = scene.heat_chunk(frame - scene.first_frame, 1)?;
    // Per camera: each person's joints in image pixels (None: behind the camera).
    let projected: Vec<Vec<Vec<Option<(f64, f64)>>>> = scene
        .cameras
        .iter()
        .map(|cam| {
            people
                .iter()
                .map(|p| p.joints.iter().map(|j| cam.project(DVec3::new(j[0] as f64, j[1] as f64, j[2] as f64)).map(|q| (q.x, q.y))).collect())
                .collect()
        })
        .collect();
    let crops: Vec<[f64; 4]> = (0..scene.cameras.len())
        .map(|c| {
            let inside: Vec<(f64, f64)> = projected[c].iter().flatten().flatten().copied().collect();
            crop(scene, c, frame, &inside)
        })
        .collect();
    let zooms: Vec<f64> = crops.iter().map(|b| VIEW_HEIGHT as f64 / (b[3] - b[1]).max(1.0)).collect();
    let widths: Vec<u32> = crops.iter().zip(&zooms).map(|(b, z)| ((b[2] - b[0]) * z).round().max(1.0) as u32).collect();
    let mut img = RgbImage::new(widths.iter().sum::<u32>() + 4 * (widths.len() as u32).saturating_sub(1), VIEW_HEIGHT);
    let mut x0 = 0u32;
    for c in 0..scene.cameras.len() {
        let (l, b, w, zoom) = (heat.layouts[c], crops[c], widths[c], zooms[c]);
        // Background: the frame, dimmed so that the skeletons stand out; or the strongest heat
        // of any joint in each cell, brightened (square root).
        let frame_image = backgrounds.get(c).and_then(Option::as_ref);
        for y in 0..VIEW_HEIGHT {
            for x in 0..w {
                let (ix, iy) = (b[0] + (x as f64 + 0.5) / zoom, b[1] + (y as f64 + 0.5) / zoom);
                let pixel = match frame_image {
                    Some(f) if (ix as u32) < f.width() && (iy as u32) < f.height() => f.get_pixel(ix as u32, iy as u32).0.map(|v| (v as f32 * 0.6) as u8),
                    Some(_) => [0, 0, 0],
                    None => {
                        let (cx, cy) = ((ix / l.scale as f64) as usize, (iy / l.scale as f64) as usize);
                        let cell = cy.min(l.height as usize - 1) * l.width as usize + cx.min(l.width as usize - 1);
                        let v = (0..NUM_JOINTS).map(|j| heat.map(0, c, j)[cell]).fold(0.0f32, f32::max);
                        [(v.clamp(0.0, 1.0).sqrt() * 200.0) as u8; 3]
                    }
                };
                img.put_pixel(x0 + x, y, Rgb(pixel));
            }
        }
        for (p, joints) in people.iter().zip(&projected[c]) {
            let colour = Rgb(PALETTE[p.person % PALETTE.len()]);
            let px: Vec<Option<(f64, f64)>> = joints.iter().map(|q| q.map(|(x, y)| ((x - b[0]) * zoom, (y - b[1]) * zoom))).collect();
            for &(a, bone_end) in &BONES {
                if let (Some(pa), Some(pb)) = (px[a], px[bone_end]) {
                    // The person's left side thinner, so that a left/right swap shows.
                    let left = LR_PAIRS.iter().any(|&(_, l)| l == a || l == bone_end);
                    line(&mut img, x0, w, pa, pb, if left { 1.0 } else { 2.5 }, colour);
                }
            }
            for q in px.iter().flatten() {
                line(&mut img, x0, w, *q, *q, 3.5, colour);
            }
        }
        x0 += w + 4;
    }
    Ok(img)
}

/// A line of half-width `r` pixels inside the view [x0, x0 + w).
fn line(img: &mut RgbImage, x0: u32, w: u32, a: (f64, f64), b: (f64, f64), r: f64, colour: Rgb<u8>) {
    let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
    let steps = (len * 2.0).ceil().max(1.0) as usize;
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let (cx, cy) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        let ri = r.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if (dx * dx + dy * dy) as f64 > r * r + 0.5 {
                    continue;
                }
                let (x, y) = ((cx + dx as f64).round() as i64, (cy + dy as f64).round() as i64);
                if x >= 0 && (x as u32) < w && y >= 0 && (y as u32) < img.height() {
                    img.put_pixel(x0 + x as u32, y as u32, colour);
                }
            }
        }
    }
}
