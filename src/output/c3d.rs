//! C3D, the biomechanics labs' binary marker format (Visual3D, Mokka, OpenSim, ezc3d): one
//! `person_<id>.c3d` per person, its 14 joints as markers named like the joints, metres, y up
//! (the frame `up::Up::to_y_up` gives; POINT:X_SCREEN / Y_SCREEN say so to viewers), 32-bit
//! floats, Intel byte order. Frames from the person's first to last, numbered from 1
//! (TRIAL:ACTUAL_START_FIELD holds the recording's frame number of the first, counted from 1
//! as C3D counts); a gap (a frame the person was not reconstructed, a joint written as a gap)
//! is the format's invalid marker: coordinates 0 and residual -1. A joint no camera saw is
//! marked as modelled data (residual 0), a seen one with residual 1 (SCALE -0.001: 1 mm; the
//! reconstruction gives no per-marker residual). Layout: the C3D User Guide (C3D.org), as the
//! `c3d` PyPI package writes it.

use crate::model::body::{JOINT_NAMES, NUM_JOINTS};
use crate::error::{Error, Result};
use std::collections::BTreeMap;

const BLOCK: usize = 512;
const PROCESSOR_INTEL: u8 = 84;
/// Negative: float data; its magnitude scales the residual (metres per residual unit).
const SCALE: f32 = -0.001;

/// One person's joints (x, y, z in the exports' y-up frame, confidence) and views per frame.
pub type Track = BTreeMap<usize, ([[f32; 4]; NUM_JOINTS], [u8; NUM_JOINTS])>;

#[derive(Clone)]
enum Value {
    Int16(Vec<i16>),
    Float(Vec<f32>),
    /// Strings padded to one width: dimensions [width, count].
    Chars(Vec<String>),
}

#[derive(Clone)]
struct Param {
    name: &'static str,
    desc: &'static str,
    value: Value,
}

/// A group's parameter records, after its own record.
fn write_group(out: &mut Vec<u8>, id: i8, name: &str, desc: &str, params: &[Param]) {
    out.extend([name.len() as u8, (-id) as u8]);
    out.extend(name.as_bytes());
    out.extend((3 + desc.len() as i16).to_le_bytes());
    out.push(desc.len() as u8);
    out.extend(desc.as_bytes());
    for p in params {
        let (kind, dims, data): (i8, Vec<u8>, Vec<u8>) = match &p.value {
            Value::Int16(v) => (2, if v.len() == 1 { vec![] } else { vec![v.len() as u8] }, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            Value::Float(v) => (4, if v.len() == 1 { vec![] } else { vec![v.len() as u8] }, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            Value::Chars(v) => {
                let width = v.iter().map(String::len).max().unwrap_or(1).max(1);
                let data = v.iter().flat_map(|s| format!("{s:width$}").into_bytes()).collect();
                (-1, if v.len() == 1 { vec![width as u8] } else { vec![width as u8, v.len() as u8] }, data)
            }
        };
        out.extend([p.name.len() as u8, id as u8]);
        out.extend(p.name.as_bytes());
        let offset = 2 + 1 + 1 + dims.len() + data.len() + 1 + p.desc.len();
        out.extend((offset as i16).to_le_bytes());
        out.push(kind as u8);
        out.push(dims.len() as u8);
        out.extend(&dims);
        out.extend(&data);
        out.push(p.desc.len() as u8);
        out.extend(p.desc.as_bytes());
    }
}

fn pad(out: &mut Vec<u8>) {
    out.resize(out.len().div_ceil(BLOCK) * BLOCK, 0);
}

/// Two 16-bit words of a frame number (low, high), as TRIAL's fields hold it.
fn words(n: usize) -> Vec<i16> {
    vec![(n & 0xffff) as u16 as i16, (n >> 16) as u16 as i16]
}

/// The C3D file of one person. `fps` is the frame rate; `name` goes into the file's
/// SUBJECTS:NAMES.
pub fn write(name: &str, track: &Track, fps: f32) -> Result<Vec<u8>> {
    let (Some(&first), Some(&last)) = (track.keys().next(), track.keys().last()) else {
        return Err(Error::Config(format!("{name}: no frames to write")));
    };
    let frames = last - first + 1;
    if frames > u32::MAX as usize || first + 1 > u32::MAX as usize {
        return Err(Error::Config(format!("{name}: {frames} frames from frame {first}: beyond what C3D's 32-bit frame fields hold")));
    }
    let u16_frames = frames.min(65535) as u16 as i16;
    let mut point = vec![
        Param { name: "USED", desc: "Number of markers", value: Value::Int16(vec![NUM_JOINTS as i16]) },
        Param { name: "SCALE", desc: "Negative: float data; residual unit in metres", value: Value::Float(vec![SCALE]) },
        Param { name: "RATE", desc: "Frames per second", value: Value::Float(vec![fps]) },
        Param { name: "DATA_START", desc: "First block of the frames", value: Value::Int16(vec![0]) },
        Param { name: "FRAMES", desc: "Number of frames", value: Value::Int16(vec![u16_frames]) },
        Param { name: "LABELS", desc: "Marker names", value: Value::Chars(JOINT_NAMES.iter().map(|s| s.to_string()).collect()) },
        Param { name: "DESCRIPTIONS", desc: "Marker descriptions", value: Value::Chars(JOINT_NAMES.iter().map(|s| format!("posefuse joint {s}")).collect()) },
        Param { name: "UNITS", desc: "Units of the marker coordinates", value: Value::Chars(vec!["m".into()]) },
        Param { name: "X_SCREEN", desc: "Screen right", value: Value::Chars(vec!["+X".into()]) },
        Param { name: "Y_SCREEN", desc: "Screen up", value: Value::Chars(vec!["+Y".into()]) },
    ];
    if frames >= 65535 {
        point.push(Param { name: "LONG_FRAMES", desc: "Number of frames", value: Value::Float(vec![frames as f32]) });
    }
    let analog = [
        Param { name: "USED", desc: "Number of analog channels", value: Value::Int16(vec![0]) },
        Param { name: "RATE", desc: "Analog samples per second (none)", value: Value::Float(vec![0.0]) },
    ];
    let trial = [
        Param { name: "ACTUAL_START_FIELD", desc: "First frame (recording's number, from 1)", value: Value::Int16(words(first + 1)) },
        Param { name: "ACTUAL_END_FIELD", desc: "Last frame (recording's number, from 1)", value: Value::Int16(words(last + 1)) },
    ];
    let subjects = [Param { name: "NAMES", desc: "Subject", value: Value::Chars(vec![name.to_string()]) }];
    let manufacturer = [Param { name: "SOFTWARE", desc: "Writer", value: Value::Chars(vec![format!("posefuse {}", env!("CARGO_PKG_VERSION"))]) }];

    // The parameter section, twice: its length fixes DATA_START.
    let section = |data_start: i16| {
        let mut p = vec![0u8, 0x50, 0, PROCESSOR_INTEL];
        let mut point = point.clone();
        point.iter_mut().filter(|q| q.name == "DATA_START").for_each(|q| q.value = Value::Int16(vec![data_start]));
        write_group(&mut p, 1, "POINT", "3D markers", &point);
        write_group(&mut p, 2, "ANALOG", "Analog channels", &analog);
        write_group(&mut p, 3, "TRIAL", "Trial", &trial);
        write_group(&mut p, 4, "SUBJECTS", "Subjects", &subjects);
        write_group(&mut p, 5, "MANUFACTURER", "Writer", &manufacturer);
        // At least one zero record (name length 0) ends the section.
        p.extend([0, 0]);
        pad(&mut p);
        p[2] = (p.len() / BLOCK) as u8;
        p
    };
    let blocks = section(0).len() / BLOCK;
    let data_start = 2 + blocks;
    let params = section(data_start as i16);

    let mut out = vec![0u8; BLOCK];
    out[0] = 2;
    out[1] = 0x50;
    out[2..4].copy_from_slice(&(NUM_JOINTS as u16).to_le_bytes());
    out[4..6].copy_from_slice(&0u16.to_le_bytes());
    out[6..8].copy_from_slice(&1u16.to_le_bytes());
    out[8..10].copy_from_slice(&(frames.min(65535) as u16).to_le_bytes());
    out[10..12].copy_from_slice(&10u16.to_le_bytes());
    out[12..16].copy_from_slice(&SCALE.to_le_bytes());
    out[16..18].copy_from_slice(&(data_start as u16).to_le_bytes());
    out[18..20].copy_from_slice(&0u16.to_le_bytes());
    out[20..24].copy_from_slice(&fps.to_le_bytes());
    out.extend(params);
    out.reserve(frames * NUM_JOINTS * 16);
    for f in first..=last {
        for k in 0..NUM_JOINTS {
            let (p, residual) = match track.get(&f) {
                Some((j, views)) if j[k][..3].iter().all(|v| v.is_finite()) => (j[k], if views[k] > 0 { 1.0f32 } else { 0.0 }),
                _ => ([0.0; 4], -1.0),
            };
            for v in [p[0], p[1], p[2], residual] {
                out.extend(v.to_le_bytes());
            }
        }
    }
    pad(&mut out);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn le16(b: &[u8], at: usize) -> u16 {
        u16::from_le_bytes([b[at], b[at + 1]])
    }

    #[test]
    fn header_and_frames_are_where_the_header_says() {
        let mut track = Track::new();
        let mut j = [[0.0f32; 4]; NUM_JOINTS];
        for (k, v) in j.iter_mut().enumerate() {
            *v = [k as f32, 1.5, -2.0, 1.0];
        }
        track.insert(600, (j, [2; NUM_JOINTS]));
        let mut hidden = j;
        hidden[3][0] = f32::NAN;
        track.insert(602, (hidden, [0; NUM_JOINTS]));
        let b = write("person_0", &track, 29.97).unwrap();
        assert_eq!(b.len() % BLOCK, 0);
        assert_eq!((b[0], b[1], b[BLOCK + 1], b[BLOCK + 3]), (2, 0x50, 0x50, PROCESSOR_INTEL));
        assert_eq!((le16(&b, 2), le16(&b, 6), le16(&b, 8)), (NUM_JOINTS as u16, 1, 3));
        let start = (le16(&b, 16) as usize - 1) * BLOCK;
        assert_eq!(start, BLOCK * (1 + b[BLOCK + 2] as usize));
        let word = |frame: usize, joint: usize, c: usize| {
            let at = start + (frame * NUM_JOINTS + joint) * 16 + c * 4;
            f32::from_le_bytes(b[at..at + 4].try_into().unwrap())
        };
        assert_eq!((word(0, 5, 0), word(0, 5, 1), word(0, 5, 3)), (5.0, 1.5, 1.0));
        // The frame between is missing, joint 3 of the last a gap, the rest modelled (no view).
        assert_eq!((word(1, 0, 0), word(1, 0, 3)), (0.0, -1.0));
        assert_eq!((word(2, 3, 0), word(2, 3, 3)), (0.0, -1.0));
        assert_eq!((word(2, 4, 0), word(2, 4, 3)), (4.0, 0.0));
    }
}
