//! One camera's recording as frames at the network's input size, decoded one at a time so that
//! memory stays one frame whatever the length: a video through the system `ffmpeg` (raw RGB on a
//! pipe, every decoded frame passed through once: none dropped or repeated), or a folder of
//! numbered images through `image`.

use super::letterbox::Letterbox;
use crate::error::{Error, Result};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};

/// A camera's recording: a video file or a folder of numbered frames.
#[derive(Clone, Debug)]
pub struct Recording {
    pub camera: String,
    pub path: PathBuf,
    /// Image size, pixels.
    pub width: usize,
    pub height: usize,
    /// Frames the container says it holds (a video), or the images found; `None` where a video
    /// does not say.
    pub frames: Option<usize>,
    pub fps: Option<f64>,
    images: Option<Vec<PathBuf>>,
}

const IMAGE_EXTENSIONS: [&str; 4] = ["png", "jpg", "jpeg", "bmp"];
const VIDEO_EXTENSIONS: [&str; 8] = ["mp4", "avi", "mov", "mkv", "webm", "m4v", "mpg", "mpeg"];

/// The recordings in `dir`, one per camera, named by the file's stem or the folder's name,
/// sorted by camera name.
pub fn recordings(dir: &Path) -> Result<Vec<Recording>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut out = Vec::new();
    for e in entries.flatten() {
        let path = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') {
            continue;
        }
        let ext = path.extension().map(|x| x.to_string_lossy().to_lowercase()).unwrap_or_default();
        if path.is_dir() {
            out.push(image_folder(&path, &name)?);
        } else if VIDEO_EXTENSIONS.contains(&ext.as_str()) {
            let camera = path.file_stem().unwrap_or_default().to_string_lossy().into_owned();
            out.push(probe(&path, camera)?);
        }
    }
    if out.is_empty() {
        return Err(Error::input(dir.display(), "no videos (.mp4, .avi, .mov, .mkv, .webm, ...) and no image folders: one per camera is expected"));
    }
    out.sort_by(|a, b| a.camera.cmp(&b.camera));
    Ok(out)
}

fn image_folder(dir: &Path, camera: &str) -> Result<Recording> {
    let mut files: Vec<(usize, PathBuf)> = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?.flatten() {
        let p = e.path();
        let ext = p.extension().map(|x| x.to_string_lossy().to_lowercase()).unwrap_or_default();
        if IMAGE_EXTENSIONS.contains(&ext.as_str()) {
            let name = p.file_name().unwrap_or_default().to_string_lossy().into_owned();
            let n = crate::input::names::last_number(&name).ok_or_else(|| Error::input(p.display(), "no frame number in the image's name"))?;
            files.push((n, p));
        }
    }
    files.sort();
    if let Some(w) = files.windows(2).find(|w| w[0].0 == w[1].0) {
        return Err(Error::input(dir.display(), format!("two images of frame {}: {} and {}", w[0].0, w[0].1.display(), w[1].1.display())));
    }
    let first = files.first().ok_or_else(|| Error::input(dir.display(), "an empty camera folder: no .png, .jpg or .bmp frames"))?;
    let (width, height) = image::image_dimensions(&first.1).map_err(|e| Error::input(first.1.display(), format!("not an image: {e}")))?;
    let images: Vec<PathBuf> = files.into_iter().map(|f| f.1).collect();
    Ok(Recording { camera: camera.to_string(), path: dir.to_path_buf(), width: width as usize, height: height as usize, frames: Some(images.len()), fps: None, images: Some(images) })
}

/// A video's size, frame count and rate (`ffprobe`).
fn probe(path: &Path, camera: String) -> Result<Recording> {
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries", "stream=width,height,nb_frames,avg_frame_rate,r_frame_rate", "-of", "default=noprint_wrappers=1"])
        .arg(path)
        .output()
        .map_err(|e| no_ffmpeg("ffprobe", e))?;
    let text = String::from_utf8_lossy(&out.stdout);
    let field = |k: &str| text.lines().find_map(|l| l.strip_prefix(&format!("{k}="))).map(str::trim).map(String::from);
    let (Some(w), Some(h)) = (field("width").and_then(|v| v.parse().ok()), field("height").and_then(|v| v.parse().ok())) else {
        let why = String::from_utf8_lossy(&out.stderr);
        let why = why.lines().last().unwrap_or("no video stream").trim().to_string();
        return Err(Error::input(path.display(), format!("not a readable video ({why})")));
    };
    let frames = field("nb_frames").and_then(|v| v.parse().ok());
    let rate = |k: &str| {
        field(k).and_then(|r| {
            let (a, b) = r.split_once('/')?;
            let (a, b): (f64, f64) = (a.parse().ok()?, b.parse().ok()?);
            (b > 0.0 && a > 0.0).then_some(a / b)
        })
    };
    // The stream's nominal rate where the mean over its timestamps is within 5% of it: a
    // looped or re-muxed VP9 stream of 60 fps averages 58.37 over its timestamps.
    let fps = match (rate("avg_frame_rate"), rate("r_frame_rate")) {
        (Some(avg), Some(nominal)) if (avg - nominal).abs() <= 0.05 * nominal => Some(nominal),
        (avg, nominal) => avg.or(nominal),
    };
    Ok(Recording { camera, path: path.to_path_buf(), width: w, height: h, frames, fps, images: None })
}

fn no_ffmpeg(tool: &str, e: std::io::Error) -> Error {
    Error::Missing(format!("cannot run `{tool}` ({e}): the videos are decoded by the system ffmpeg (`apt-get install ffmpeg`)"))
}

/// Frames of a recording, scaled and padded into the network's input (`Letterbox`), from frame
/// `first` on.
pub struct Frames {
    source: Source,
    letterbox: Letterbox,
    path: PathBuf,
    /// The next frame's number in the recording.
    pub next: usize,
}

enum Source {
    Video { child: Child, stdout: ChildStdout },
    Images { files: Vec<PathBuf> },
}

impl Recording {
    /// Its frames from `first` on, at the network's input size.
    pub fn frames(&self, letterbox: Letterbox, first: usize) -> Result<Frames> {
        let source = match &self.images {
            Some(files) => Source::Images { files: files.clone() },
            None => {
                let (w, h) = letterbox.scaled;
                // select= skips the frames before `first` after decoding (every frame counted);
                // passthrough keeps each decoded frame once, whatever the timestamps say.
                let filter = format!("select=gte(n\\,{first}),scale={w}:{h}:flags=area");
                let mut child = Command::new("ffmpeg")
                    .args(["-v", "error", "-nostdin", "-i"])
                    .arg(&self.path)
                    .args(["-map", "0:v:0", "-vf", &filter, "-fps_mode", "passthrough", "-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
                    .stdout(Stdio::piped())
                    .stderr(Stdio::piped())
                    .spawn()
                    .map_err(|e| no_ffmpeg("ffmpeg", e))?;
                let stdout = child.stdout.take().expect("piped");
                Source::Video { child, stdout }
            }
        };
        Ok(Frames { source, letterbox, path: self.path.clone(), next: first })
    }
}

impl Frames {
    /// The next frame as the network's input (RGB, row-major), or `None` at the end.
    pub fn next_frame(&mut self) -> Result<Option<Vec<u8>>> {
        let lb = self.letterbox;
        let frame = match &mut self.source {
            Source::Images { files } => {
                let Some(path) = files.get(self.next) else { return Ok(None) };
                let img = image::open(path).map_err(|e| Error::input(path.display(), format!("not an image: {e}")))?.to_rgb8();
                if (img.width() as usize, img.height() as usize) != lb.image {
                    return Err(Error::input(path.display(), format!("{}x{} where the camera's first frame is {}x{}", img.width(), img.height(), lb.image.0, lb.image.1)));
                }
                let scaled = image::imageops::resize(&img, lb.scaled.0 as u32, lb.scaled.1 as u32, image::imageops::FilterType::Triangle);
                lb.pad(scaled.as_raw())
            }
            Source::Video { child, stdout } => {
                let mut buf = vec![0u8; lb.scaled.0 * lb.scaled.1 * 3];
                match read_full(stdout, &mut buf).map_err(|e| Error::io(&self.path, e))? {
                    0 => {
                        let status = child.wait().map_err(|e| Error::io(&self.path, e))?;
                        let mut err = String::new();
                        if let Some(mut s) = child.stderr.take() {
                            let _ = s.read_to_string(&mut err);
                        }
                        if !status.success() || !err.trim().is_empty() {
                            let why = err.lines().last().unwrap_or("ffmpeg failed").trim().to_string();
                            return Err(Error::input(self.path.display(), format!("decoding failed at frame {} ({why})", self.next)));
                        }
                        return Ok(None);
                    }
                    n if n < buf.len() => return Err(Error::input(self.path.display(), format!("frame {} ends early: a truncated video", self.next))),
                    _ => lb.pad(&buf),
                }
            }
        };
        self.next += 1;
        Ok(Some(frame))
    }
}

impl Drop for Frames {
    fn drop(&mut self) {
        if let Source::Video { child, .. } = &mut self.source {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Reads until `buf` is full or the stream ends; the bytes read.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}
