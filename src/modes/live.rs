//! Following a keypoint folder while a detector writes it (`posefuse live`): which frames have
//! arrived from every camera. A file counts once it has been seen twice with the same size
//! (a detector writing it in pieces is not read half-written; one that pauses longer than a
//! poll is caught by the reader, and `posefuse live` reads again); a frame is ready when every
//! camera's file has arrived, or `timeout` after its first file arrived (the cameras missing
//! then are said once each, and read as seeing nobody there, as the batch reader does). The
//! camera folders are listed again on every look, so that one the detector makes late is
//! waited for like the others rather than read unawaited by each step's reader; a file that
//! is gone at a look (a detector removing old files) no longer counts, and a frame left with
//! none is lost (`take_lost`).
//!
//! `Window` is the sliding window over the ready frames: which frames a step reconstructs
//! (the context already written, the frames that become final, the newer ones as look-ahead)
//! and the identities carried from step to step.

use crate::PoseFrame;
use crate::error::{Error, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Clone, Copy, Debug)]
struct Seen {
    size: u64,
    /// When it was first seen at the size it has now: when its last byte arrived.
    since: Instant,
    /// Seen twice at that size: complete.
    whole: bool,
}

/// The files seen so far, per frame and camera.
pub struct Arrivals {
    /// The keypoint folder, looked at again on every poll: a camera folder the detector
    /// creates later joins (its frames are then waited for as the others' are).
    dir: PathBuf,
    pub cameras: Vec<PathBuf>,
    frames: BTreeMap<usize, Vec<Option<Seen>>>,
    /// Cameras already said to be missing a frame.
    said: BTreeSet<usize>,
    /// Frames before this are not looked at (already written).
    pub from: usize,
    /// The earliest frame with a file in any camera folder at the last poll, written or not:
    /// a detector that removes old files leaves nothing before it to read.
    pub earliest: Option<usize>,
    /// Frames not yet written whose every file was removed (`take_lost`).
    lost: Vec<usize>,
}

impl Arrivals {
    /// The camera folders of `dir` (as the batch reader finds them: names containing "json").
    pub fn new(dir: &std::path::Path, from: usize) -> Result<Arrivals> {
        let cameras = crate::input::camera_folders(dir, |n| n.to_lowercase().contains("json"))?;
        if cameras.is_empty() {
            return Err(Error::input(dir.display(), "no camera folders (sub-folders whose names contain \"json\") yet"));
        }
        Ok(Arrivals { dir: dir.to_path_buf(), cameras, frames: BTreeMap::new(), said: BTreeSet::new(), from, earliest: None, lost: Vec::new() })
    }

    /// Camera folders that appeared since the last look join, each said once. Returns whether
    /// any did.
    fn rescan(&mut self) -> bool {
        // A folder that cannot be listed just now is looked at again at the next poll.
        let Ok(folders) = crate::input::camera_folders(&self.dir, |n| n.to_lowercase().contains("json")) else { return false };
        let mut news = false;
        for f in folders {
            if !self.cameras.contains(&f) {
                log::info!("{}: a new camera folder, followed from frame {}", f.display(), self.from);
                self.cameras.push(f);
                for cams in self.frames.values_mut() {
                    cams.push(None);
                }
                news = true;
            }
        }
        news
    }

    /// Looks at every camera folder once; returns whether anything new was seen.
    pub fn poll(&mut self, now: Instant) -> bool {
        let mut news = self.rescan();
        let mut earliest = None;
        // (frame, camera) of the files listed, and which folders could be listed.
        let (mut listed, mut looked) = (BTreeSet::new(), vec![false; self.cameras.len()]);
        for (c, dir) in self.cameras.iter().enumerate() {
            let Ok(entries) = std::fs::read_dir(dir) else { continue };
            looked[c] = true;
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if !name.ends_with(".json") || name.starts_with('.') {
                    continue;
                }
                let Some(frame) = crate::input::last_number(&name) else { continue };
                earliest = Some(earliest.map_or(frame, |f: usize| f.min(frame)));
                if frame < self.from {
                    continue;
                }
                listed.insert((frame, c));
                let size = e.metadata().map(|m| m.len()).unwrap_or(0);
                let n = self.cameras.len();
                let slot = &mut self.frames.entry(frame).or_insert_with(|| vec![None; n])[c];
                match slot {
                    Some(s) if s.size == size => {
                        news |= !s.whole && size > 0;
                        s.whole |= size > 0;
                    }
                    _ => {
                        *slot = Some(Seen { size, since: now, whole: false });
                        news = true;
                    }
                }
            }
        }
        self.earliest = earliest;
        // A file seen before and gone now (a detector removing old files) is not there to read:
        // its camera is missing from that frame, and a frame left with no file is lost.
        let mut gone = Vec::new();
        for (&f, cams) in self.frames.iter_mut() {
            for (c, slot) in cams.iter_mut().enumerate() {
                if looked[c] && slot.is_some() && !listed.contains(&(f, c)) {
                    *slot = None;
                }
            }
            if cams.iter().all(Option::is_none) {
                gone.push(f);
            }
        }
        for f in gone {
            self.frames.remove(&f);
            self.lost.push(f);
        }
        news
    }

    /// Whether a file with content has been seen once and not yet again at the same size (a
    /// poll later it is whole): the run does not end with it unread.
    pub fn unsettled(&self) -> bool {
        self.frames.values().flatten().flatten().any(|s| !s.whole && s.size > 0)
    }

    /// The frames lost since the last call (every file removed before it was written), in order.
    pub fn take_lost(&mut self) -> Vec<usize> {
        let mut lost = std::mem::take(&mut self.lost);
        lost.sort();
        lost
    }

    /// When a frame's last file arrived, if the frame is ready at `now`: every camera's file
    /// whole, or `timeout` after its first file with the files that are there whole.
    fn ready_at(cams: &[Option<Seen>], now: Instant, timeout: Duration) -> Option<Instant> {
        let there: Vec<&Seen> = cams.iter().flatten().collect();
        if there.iter().any(|s| !s.whole) {
            return None;
        }
        let last = there.iter().map(|s| s.since).max()?;
        if there.len() == cams.len() {
            return Some(last);
        }
        let first = there.iter().map(|s| s.since).min()?;
        (now >= first + timeout).then_some(last)
    }

    /// The frames from `from` on that are ready at `now`, in order, up to the first that is
    /// not, with when each one's last file arrived. A missing camera is said once.
    pub fn ready(&mut self, now: Instant, timeout: Duration) -> Vec<(usize, Instant)> {
        let mut out = Vec::new();
        let mut missing = Vec::new();
        for (&f, cams) in self.frames.range(self.from..) {
            match Self::ready_at(cams, now, timeout) {
                Some(t) => {
                    missing.extend(cams.iter().enumerate().filter(|(_, s)| s.is_none()).map(|(c, _)| (c, f)));
                    out.push((f, t));
                }
                None => break,
            }
        }
        for (c, f) in missing {
            if self.said.insert(c) {
                log::warn!("{}: no file for frame {f} after {:.1} s: frames it misses are processed with the other cameras (said once)", self.cameras[c].display(), timeout.as_secs_f64());
            }
        }
        out
    }

    /// Forget the frames before `f` (written).
    pub fn drop_before(&mut self, f: usize) {
        self.from = f;
        self.frames = self.frames.split_off(&f);
    }
}

/// One step of the window: reconstruct frames `from..=to`; `finals` (with when each one's last
/// file arrived) are written after it.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    pub from: usize,
    pub to: usize,
    pub finals: Vec<(usize, Instant)>,
}

/// The sliding window of `posefuse live` (module doc).
pub struct Window {
    /// Ready frames that wait behind the newest before they are final.
    pub latency: usize,
    /// Frames already written that each step reconstructs again (at least 1 kept).
    pub context: usize,
    /// The last frame to write.
    pub until: Option<usize>,
    /// The last frame written.
    pub last: Option<usize>,
    /// The poses of the last `context` frames written, with their global identities.
    tail: Vec<PoseFrame>,
    next_id: usize,
}

impl Window {
    /// A window after frame `last` (`None`: nothing written yet), whose last frames held `tail`
    /// and whose identities so far are below `next_id`.
    pub fn new(latency: usize, context: usize, until: Option<usize>, last: Option<usize>, tail: Vec<PoseFrame>, next_id: usize) -> Window {
        Window { latency, context, until, last, tail, next_id }
    }

    /// Whether frame `until` is among the ready ones (the run can end).
    pub fn reached_until(&self, ready: &[(usize, Instant)]) -> bool {
        self.until.is_some_and(|u| ready.last().is_some_and(|r| r.0 >= u))
    }

    /// The next step over the `ready` frames (`Arrivals::ready`), none while no frame is final:
    /// all but the newest `latency` are final, all of them once the run `ended`; the window
    /// starts at the context (never before `earliest`, the earliest file left) and ends at the
    /// newest ready frame (at most `until`).
    pub fn plan(&self, ready: &[(usize, Instant)], ended: bool, earliest: usize) -> Option<Step> {
        let keep = if ended { ready.len() } else { ready.len().saturating_sub(self.latency) };
        let finals: Vec<(usize, Instant)> = ready[..keep].iter().copied().filter(|f| self.until.is_none_or(|u| f.0 <= u)).collect();
        let (&(first_final, _), &(newest, _)) = (finals.first()?, ready.last()?);
        let from = self.tail.iter().map(|p| p.frame).min().unwrap_or(first_final).min(first_final).max(earliest);
        let to = self.until.map_or(newest, |u| newest.min(u));
        Some(Step { from, to, finals })
    }

    /// Takes a step's poses (the window's own identities) and returns the final frames' poses
    /// with the identities carried over from the frames written (`identities::carry`), frame by
    /// frame in `step.finals`' order; the context moves on to the last `context` frames written.
    pub fn commit(&mut self, step: &Step, poses: Vec<PoseFrame>) -> Vec<(usize, Vec<PoseFrame>)> {
        let ids = crate::identities::carry(&self.tail, &poses, &mut self.next_id);
        let global: Vec<PoseFrame> = poses.into_iter().map(|p| PoseFrame { person: ids[&p.person], ..p }).collect();
        let out = step.finals.iter().map(|&(f, _)| (f, global.iter().filter(|p| p.frame == f).cloned().collect())).collect();
        let Some(&(last_final, _)) = step.finals.last() else { return out };
        self.last = Some(last_final);
        let mut recent: Vec<usize> = self.tail.iter().map(|p| p.frame).chain(step.finals.iter().map(|f| f.0)).collect();
        recent.sort();
        recent.dedup();
        let keep_from = recent[recent.len().saturating_sub(self.context.max(1))];
        self.tail = global.into_iter().filter(|p| p.frame >= keep_from && p.frame <= last_final).collect();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A camera folder the detector makes after live started is followed: the frames it has
    /// not delivered wait for it (up to the timeout) instead of being read without it.
    #[test]
    fn a_camera_folder_made_later_is_waited_for() {
        let dir = std::env::temp_dir().join(format!("posefuse-arrivals-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let write = |cam: &str, f: usize| {
            std::fs::create_dir_all(dir.join(cam)).unwrap();
            std::fs::write(dir.join(cam).join(format!("{cam}_{f:012}_keypoints.json")), "{\"people\": []}").unwrap();
        };
        write("cam1_json", 0);
        let mut arrivals = Arrivals::new(&dir, 0).unwrap();
        let (t0, timeout) = (Instant::now(), Duration::from_secs(2));
        assert!(arrivals.poll(t0));
        arrivals.poll(t0);
        assert_eq!(arrivals.ready(t0, timeout).iter().map(|r| r.0).collect::<Vec<_>>(), [0]);
        arrivals.drop_before(1);

        write("cam1_json", 1);
        write("cam2_json", 2);
        assert!(arrivals.poll(t0));
        arrivals.poll(t0);
        assert_eq!(arrivals.cameras.len(), 2);
        // Frame 1 has cam1's file only, frame 2 cam2's: neither is ready before the timeout,
        // both are after it (each without the camera it misses).
        assert!(arrivals.ready(t0, timeout).is_empty());
        assert_eq!(arrivals.ready(t0 + timeout, timeout).iter().map(|r| r.0).collect::<Vec<_>>(), [1, 2]);
        write("cam2_json", 1);
        arrivals.poll(t0);
        arrivals.poll(t0);
        assert_eq!(arrivals.ready(t0, timeout).iter().map(|r| r.0).collect::<Vec<_>>(), [1]);
        // Frame 2's one file removed before it was written: the frame is lost, not waited for.
        std::fs::remove_file(dir.join("cam2_json").join(format!("cam2_json_{:012}_keypoints.json", 2))).unwrap();
        arrivals.poll(t0);
        assert_eq!(arrivals.take_lost(), [2]);
        assert_eq!(arrivals.ready(t0 + timeout, timeout).iter().map(|r| r.0).collect::<Vec<_>>(), [1]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn pose(person: usize, frame: usize, x: f32) -> PoseFrame {
        PoseFrame { person, frame, joints: [[x, 0.0, 1.0, 1.0]; crate::model::body::NUM_JOINTS], views: [2; crate::model::body::NUM_JOINTS] }
    }

    /// The window makes all but the newest `latency` ready frames final (all at the end, none
    /// past `until`), reconstructs from its context on, and carries identities across steps.
    #[test]
    fn the_window_holds_back_latency_frames_and_carries_identities() {
        let t0 = Instant::now();
        let ready = |r: std::ops::RangeInclusive<usize>| r.map(|f| (f, t0)).collect::<Vec<_>>();
        let mut w = Window::new(3, 2, Some(20), None, Vec::new(), 0);
        assert_eq!(w.plan(&ready(0..=2), false, 0), None, "three ready frames are all look-ahead");
        let step = w.plan(&ready(0..=5), false, 0).unwrap();
        assert_eq!((step.from, step.to, step.finals.iter().map(|f| f.0).collect::<Vec<_>>()), (0, 5, vec![0, 1, 2]));
        // Two people in the window's own numbering, 7 and 9.
        let poses: Vec<PoseFrame> = (0..=5).flat_map(|f| [pose(7, f, 0.0), pose(9, f, 2.0)]).collect();
        let written = w.commit(&step, poses);
        assert_eq!(written.iter().map(|w| w.0).collect::<Vec<_>>(), [0, 1, 2]);
        let id_at = |frames: &[(usize, Vec<PoseFrame>)], x: f32| frames[0].1.iter().find(|p| p.joints[0][0] == x).unwrap().person;
        let (a, b) = (id_at(&written, 0.0), id_at(&written, 2.0));
        assert_ne!(a, b);
        assert_eq!(w.last, Some(2));
        // The next step starts at the context (the last 2 frames written) and keeps the ids,
        // whatever the window numbers its people.
        let step = w.plan(&ready(3..=7), false, 0).unwrap();
        assert_eq!((step.from, step.to, step.finals.iter().map(|f| f.0).collect::<Vec<_>>()), (1, 7, vec![3, 4]));
        let poses: Vec<PoseFrame> = (1..=7).flat_map(|f| [pose(0, f, 2.0), pose(1, f, 0.0)]).collect();
        let written = w.commit(&step, poses);
        assert_eq!((id_at(&written, 0.0), id_at(&written, 2.0)), (a, b));
        // At the end every ready frame is final, but none past `until`; a frame before the
        // earliest file left is not read.
        let step = w.plan(&ready(5..=25), true, 4).unwrap();
        assert_eq!((step.from, step.to), (4, 20));
        assert_eq!(step.finals.last().unwrap().0, 20);
        assert!(w.reached_until(&ready(5..=25)) && !w.reached_until(&ready(5..=19)));
    }
}
