//! Which way is up in a reconstruction's world, and the rotation that makes it +Y for the
//! exports whose consumers expect y-up (OpenSim's TRC, C3D as OpenSim reads it, BVH, the
//! viewer). Calibrations fix their own world: Shelf and Campus are z-up, CMU Panoptic y-down,
//! Pose2Sim's Qualisys worlds z-up, a checkerboard's whatever way the board lay.
//!
//! Detected (`--up auto`) from the reconstruction: the floor's normal from the feet (a plane
//! fitted to the ankles where they spread over the floor), oriented towards the torsos; where
//! the feet do not span a plane (one person standing still, legs hidden) the torsos' median
//! axis (hip centre to shoulder centre: people stand, though they lean: one who bends over a
//! table tilts it by 20-40 degrees). Within `SNAP_DEG` of a world axis (`SNAP_TORSO_DEG` for the
//! torsos' axis) the axis itself is taken, so an axis-aligned world is exported with its
//! coordinates permuted, not rotated by a few degrees.

use crate::eval::motion::median;
use crate::model::body::{L_ANKLE, L_HIP, L_SHOULDER, R_ANKLE, R_HIP, R_SHOULDER};
use crate::poses::PoseFrame;
use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A floor normal within this angle of a world axis is that axis.
const SNAP_DEG: f64 = 10.0;
/// The torsos' axis within this angle of a world axis is that axis (the Pose2Sim demo's one
/// person, bending forward, gives 24 degrees off its world's z).
const SNAP_TORSO_DEG: f64 = 30.0;
/// The feet span a floor when their spread (std) along the plane's second direction is at
/// least this (metres) and the normal's at most `FLAT_RATIO` of it.
/// (One person stepping in place spreads their ankles by 0.23 m, too little to fit a floor
/// to: the Pose2Sim demo's plane is 18 degrees off; people walking about spread them metres.)
const MIN_FLOOR_SPREAD_M: f64 = 0.5;
const FLAT_RATIO: f64 = 0.25;
/// A floor normal more than this from the torsos' axis is not the floor (the feet of one
/// walk along a line, a staircase): the torsos' axis is taken.
const FLOOR_VS_TORSO_DEG: f64 = 30.0;
/// `reconstruct` warns where a given `--up` is further than this from the detected one.
pub const GIVEN_VS_DETECTED_DEG: f64 = 45.0;
/// Joints below this confidence are not used to find up.
const MIN_CONFIDENCE: f32 = 0.5;

/// What `--up` says: detect, or a signed world axis.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum UpChoice {
    #[default]
    Auto,
    Axis(DVec3),
}

impl std::str::FromStr for UpChoice {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<UpChoice, String> {
        let (sign, axis) = match s.trim().strip_prefix('-') {
            Some(a) => (-1.0, a),
            None => (1.0, s.trim().strip_prefix('+').unwrap_or(s.trim())),
        };
        let v = match axis {
            "auto" if sign > 0.0 => return Ok(UpChoice::Auto),
            "x" => DVec3::X,
            "y" => DVec3::Y,
            "z" => DVec3::Z,
            _ => return Err(format!("unknown up axis {s:?}: choose auto, x, y, z, -x, -y or -z")),
        };
        Ok(UpChoice::Axis(v * sign))
    }
}

impl std::fmt::Display for UpChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            UpChoice::Auto => f.write_str("auto"),
            UpChoice::Axis(a) => f.write_str(&axis_name(*a).unwrap_or_else(|| format!("{a:?}"))),
        }
    }
}

// As `--up` writes it ("auto", "+z", ...), in a run's recorded options.
impl Serialize for UpChoice {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for UpChoice {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<UpChoice, D::Error> {
        String::deserialize(d)?.parse().map_err(serde::de::Error::custom)
    }
}

/// The world's up and how it was found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Up {
    /// Unit vector in world coordinates.
    pub axis: [f64; 3],
    /// "+z", "-y", ... or "tilted" when no world axis is near enough (`SNAP_DEG`).
    pub name: String,
    /// "given", "floor" (the feet), "torso", or "assumed" (+z: nothing to detect it from).
    pub from: &'static str,
    /// Angle between the detected direction and `axis` (0 when given), degrees.
    pub off_axis_deg: f64,
    /// The floor's own normal (not snapped to an axis): given, or fitted to the feet; None when
    /// up is the torsos' axis or assumed.
    #[serde(skip)]
    pub floor: Option<[f64; 3]>,
}

impl Up {
    pub fn given(axis: DVec3) -> Up {
        Up { axis: axis.into(), name: axis_name(axis).unwrap_or_else(|| "tilted".into()), from: "given", off_axis_deg: 0.0, floor: Some(axis.into()) }
    }

    /// The rotation taking world coordinates to ones whose +Y is up: the shortest arc from
    /// `axis` to +Y (z-up: X = x, Y = z, Z = -y), for y-down a half turn about x (X = x,
    /// Y = -y, Z = -z).
    pub fn to_y_up(&self) -> DMat3 {
        let a = DVec3::from(self.axis);
        if a.dot(DVec3::Y) < -1.0 + 1e-12 {
            return DMat3::from_rotation_x(std::f64::consts::PI);
        }
        let m = DMat3::from_quat(DQuat::from_rotation_arc(a, DVec3::Y));
        // An axis's rotation permutes and negates coordinates: exactly, without 1e-16 terms.
        match self.name.as_str() {
            "tilted" => m,
            _ => DMat3::from_cols_array(&m.to_cols_array().map(f64::round)),
        }
    }

    /// `p` (world) in the y-up frame, f32 as the exports write it.
    pub fn y_up(&self, m: &DMat3, p: [f32; 3]) -> [f32; 3] {
        let v = *m * DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        // Exact for the axis-aligned case: the matrix holds only 0 and +-1 there.
        [v.x as f32, v.y as f32, v.z as f32]
    }
}

impl std::fmt::Display for Up {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.from {
            "given" => write!(f, "{} (given)", self.name),
            "assumed" => write!(f, "{} (assumed: no pose to detect it from)", self.name),
            "floor" => write!(f, "{} (the floor's normal from the feet, {:.1} deg off the axis)", self.name, self.off_axis_deg),
            _ => write!(f, "{} (the torsos' axis, {:.1} deg off the axis)", self.name, self.off_axis_deg),
        }
    }
}

/// "+x" ... "-z" for a world axis (None for any other direction).
fn axis_name(v: DVec3) -> Option<String> {
    nearest_axis(v).filter(|(_, deg)| *deg < 1e-9).map(|(a, _)| {
        let (i, s) = (0..3).map(|i| (i, a[i])).find(|(_, x)| *x != 0.0).unwrap();
        format!("{}{}", if s > 0.0 { '+' } else { '-' }, ['x', 'y', 'z'][i])
    })
}

fn nearest_axis(v: DVec3) -> Option<(DVec3, f64)> {
    let axes = [DVec3::X, DVec3::Y, DVec3::Z, -DVec3::X, -DVec3::Y, -DVec3::Z];
    axes.into_iter().map(|a| (a, v.angle_between(a).to_degrees())).min_by(|a, b| a.1.total_cmp(&b.1))
}

/// `--up` resolved on `poses`: given, or detected (module doc). With nothing to detect it from
/// (no pose with confident hips and shoulders) it is +z, warned: the run's other outputs are
/// not lost for it.
pub fn resolve(choice: UpChoice, poses: &[PoseFrame]) -> Up {
    match choice {
        UpChoice::Axis(a) => Up::given(a),
        UpChoice::Auto => match detect(poses) {
            Some(up) => {
                if up.name == "tilted" {
                    log::warn!("up: {up}; the y-up exports are rotated to it. Pass --up (x, y, z, -x, -y or -z) if the world is axis-aligned");
                }
                up
            }
            None => {
                log::warn!("cannot tell which way is up: no pose has confident hips and shoulders; the y-up exports take +z. Pass --up (x, y, z, -x, -y or -z)");
                Up { from: "assumed", floor: None, ..Up::given(DVec3::Z) }
            }
        },
    }
}

fn point(j: &[f32; 4]) -> Option<DVec3> {
    (j[3] >= MIN_CONFIDENCE && j[..3].iter().all(|v| v.is_finite())).then(|| DVec3::new(j[0] as f64, j[1] as f64, j[2] as f64))
}

/// Up from the feet and torsos of `poses` (module doc); None without a torso to go on.
pub fn detect(poses: &[PoseFrame]) -> Option<Up> {
    let mut torso: [Vec<f64>; 3] = Default::default();
    let mut feet = Vec::new();
    for p in poses {
        let j = &p.joints;
        if let (Some(rh), Some(lh), Some(rs), Some(ls)) = (point(&j[R_HIP]), point(&j[L_HIP]), point(&j[R_SHOULDER]), point(&j[L_SHOULDER])) {
            let axis = ((rs + ls) - (rh + lh)).normalize_or_zero();
            if axis != DVec3::ZERO {
                (0..3).for_each(|k| torso[k].push(axis[k]));
            }
        }
        feet.extend([R_ANKLE, L_ANKLE].iter().filter_map(|&a| point(&j[a])));
    }
    if torso[0].is_empty() {
        return None;
    }
    let torso_axis = DVec3::from(torso.map(|mut v| median(&mut v))).normalize_or_zero();
    if torso_axis == DVec3::ZERO {
        return None;
    }
    let (dir, from) = match floor_normal(&feet) {
        Some(n) => {
            let n = if n.dot(torso_axis) < 0.0 { -n } else { n };
            if n.angle_between(torso_axis).to_degrees() <= FLOOR_VS_TORSO_DEG { (n, "floor") } else { (torso_axis, "torso") }
        }
        None => (torso_axis, "torso"),
    };
    let (axis, deg) = nearest_axis(dir)?;
    let snap = if from == "floor" { SNAP_DEG } else { SNAP_TORSO_DEG };
    let floor = (from == "floor").then(|| dir.into());
    Some(match deg <= snap {
        true => Up { axis: axis.into(), name: axis_name(axis).expect("a world axis"), from, off_axis_deg: deg, floor },
        false => Up { axis: dir.into(), name: "tilted".into(), from, off_axis_deg: deg, floor },
    })
}

/// The normal of the plane the points lie on, where they span one (`MIN_FLOOR_SPREAD_M`,
/// `FLAT_RATIO`): the covariance's eigenvector of least variance.
fn floor_normal(points: &[DVec3]) -> Option<DVec3> {
    if points.len() < 10 {
        return None;
    }
    let mean = points.iter().copied().sum::<DVec3>() / points.len() as f64;
    let mut c = DMat3::ZERO;
    for p in points {
        let d = *p - mean;
        c += DMat3::from_cols(d * d.x, d * d.y, d * d.z);
    }
    c *= 1.0 / points.len() as f64;
    let (values, vectors) = symmetric_eigen(c);
    // values ascending.
    let (smallest, second) = (values[0].max(0.0).sqrt(), values[1].max(0.0).sqrt());
    (second >= MIN_FLOOR_SPREAD_M && smallest <= FLAT_RATIO * second).then_some(vectors[0])
}

/// Eigenvalues (ascending) and unit eigenvectors of a symmetric 3x3 matrix, by Jacobi
/// rotations (a few sweeps suffice for 3x3).
fn symmetric_eigen(m: DMat3) -> ([f64; 3], [DVec3; 3]) {
    let mut a = m.to_cols_array_2d();
    let mut v = DMat3::IDENTITY.to_cols_array_2d();
    for _ in 0..50 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        if off < 1e-15 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let (c, s) = (1.0 / (t * t + 1.0).sqrt(), t / (t * t + 1.0).sqrt());
            for k in 0..3 {
                let (akp, akq) = (a[k][p], a[k][q]);
                a[k][p] = c * akp - s * akq;
                a[k][q] = s * akp + c * akq;
            }
            for k in 0..3 {
                let (apk, aqk) = (a[p][k], a[q][k]);
                a[p][k] = c * apk - s * aqk;
                a[q][k] = s * apk + c * aqk;
            }
            for row in v.iter_mut() {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    // a[row][col] and v[row][col]: column k of the accumulated rotation is eigenvector k.
    let mut order = [0, 1, 2];
    order.sort_by(|&i, &j| a[i][i].total_cmp(&a[j][j]));
    let vec = |k: usize| DVec3::new(v[0][k], v[1][k], v[2][k]).normalize();
    (order.map(|k| a[k][k]), order.map(vec))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::body::NUM_JOINTS;

    /// A standing person at `at` on a floor whose normal is `up`.
    fn standing(at: DVec3, up: DVec3, frame: usize) -> PoseFrame {
        let side = up.any_orthonormal_vector();
        let mut joints = [[0.0f32, 0.0, 0.0, 1.0]; NUM_JOINTS];
        let mut put = |j: usize, p: DVec3| joints[j] = [p.x as f32, p.y as f32, p.z as f32, 1.0];
        put(R_ANKLE, at - side * 0.1 + up * 0.08);
        put(L_ANKLE, at + side * 0.1 + up * 0.08);
        put(R_HIP, at - side * 0.1 + up * 0.9);
        put(L_HIP, at + side * 0.1 + up * 0.9);
        put(R_SHOULDER, at - side * 0.2 + up * 1.4);
        put(L_SHOULDER, at + side * 0.2 + up * 1.4);
        PoseFrame { person: 0, frame, joints, views: [2; NUM_JOINTS] }
    }

    fn walking(up: DVec3) -> Vec<PoseFrame> {
        let (a, b) = (up.any_orthonormal_pair().0, up.any_orthonormal_pair().1);
        (0..40).map(|f| standing(a * (f as f64 * 0.37).sin() * 2.0 + b * (f as f64 * 0.23).cos() * 1.5, up, f)).collect()
    }

    #[test]
    fn axis_worlds_are_found_from_the_feet() {
        for (up, name) in [(DVec3::Z, "+z"), (-DVec3::Y, "-y"), (DVec3::Y, "+y"), (-DVec3::X, "-x")] {
            let u = detect(&walking(up)).unwrap();
            assert_eq!((u.name.as_str(), u.from), (name, "floor"), "{up}");
            assert!(u.off_axis_deg < 1e-6);
            let m = u.to_y_up();
            assert!((m * up - DVec3::Y).length() < 1e-12, "{up} -> {}", m * up);
            assert!((m.determinant() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn z_up_is_opensims_convention_and_y_down_a_half_turn() {
        let z = Up::given(DVec3::Z).to_y_up();
        assert!((z * DVec3::new(1.0, 2.0, 3.0) - DVec3::new(1.0, 3.0, -2.0)).length() < 1e-12);
        let y_down = Up::given(-DVec3::Y).to_y_up();
        assert!((y_down * DVec3::new(1.0, 2.0, 3.0) - DVec3::new(1.0, -2.0, -3.0)).length() < 1e-12);
    }

    #[test]
    fn a_tilted_world_is_kept_tilted_and_one_person_standing_still_uses_the_torso() {
        let tilted = DVec3::new(0.0, 0.5, 1.0).normalize();
        let u = detect(&walking(tilted)).unwrap();
        assert_eq!((u.name.as_str(), u.from), ("tilted", "floor"));
        assert!((DVec3::from(u.axis) - tilted).length() < 1e-6);
        // Standing still and bending forward (shoulders 25 cm ahead of the hips: 27 degrees).
        let bent: Vec<PoseFrame> = (0..40).map(|f| {
            let mut p = standing(DVec3::ZERO, DVec3::Z, f);
            p.joints[R_SHOULDER][1] += 0.25;
            p.joints[L_SHOULDER][1] += 0.25;
            p
        }).collect();
        let u = detect(&bent).unwrap();
        assert_eq!((u.name.as_str(), u.from), ("+z", "torso"));
        assert!((u.off_axis_deg - 26.57).abs() < 0.1, "{}", u.off_axis_deg);
    }

    #[test]
    fn up_is_parsed_and_nothing_to_go_on_is_assumed_z() {
        assert_eq!("-y".parse::<UpChoice>(), Ok(UpChoice::Axis(-DVec3::Y)));
        assert_eq!("z".parse::<UpChoice>(), Ok(UpChoice::Axis(DVec3::Z)));
        assert_eq!("auto".parse::<UpChoice>(), Ok(UpChoice::Auto));
        assert!("up".parse::<UpChoice>().is_err());
        for s in ["auto", "+x", "-y", "+z"] {
            let c: UpChoice = s.parse().unwrap();
            assert_eq!(c.to_string(), s);
            assert_eq!(serde_json::from_str::<UpChoice>(&serde_json::to_string(&c).unwrap()).unwrap(), c);
        }
        let mut p = standing(DVec3::ZERO, DVec3::Z, 0);
        p.joints[R_HIP][3] = 0.0;
        let u = resolve(UpChoice::Auto, &[p]);
        assert_eq!((u.name.as_str(), u.from), ("+z", "assumed"));
    }
}
#[cfg(test)]
mod eigen_tests {
    #[test]
    fn the_least_eigenvector_of_a_rotated_diagonal_is_its_rotated_axis() {
        let r = glam::DMat3::from_euler(glam::EulerRot::XYZ, 0.3, -0.7, 1.1);
        let m = r * glam::DMat3::from_diagonal(glam::DVec3::new(4.0, 1.0, 0.01)) * r.transpose();
        let (v, e) = super::symmetric_eigen(m);
        assert!((v[0] - 0.01).abs() < 1e-9 && (v[2] - 4.0).abs() < 1e-9);
        assert!(e[0].dot(r.col(2)).abs() > 1.0 - 1e-9);
    }
}
