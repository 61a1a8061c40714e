//! Pinhole cameras with OpenCV lens distortion: projection, back-projection to rays, and the
//! point closest to several rays. Host-side geometry is f64; the data-term kernel projects in
//! f32 with the same formula (see `GpuCamera`).

use glam::{DMat3, DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// Points closer to the image plane than this (metres, camera z) are never projected.
pub const MIN_DEPTH: f64 = 1e-3;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    pub name: String,
    /// Image size in pixels.
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// OpenCV order: k1, k2, p1, p2, k3.
    pub dist: [f64; 5],
    /// World-to-camera rotation (rows), camera frame x right, y down, z forward.
    pub rotation: [[f64; 3]; 3],
    /// World-to-camera translation in metres: x_cam = R x_world + t.
    pub translation: [f64; 3],
}

/// The largest image side a calibration may give (pixels): beyond any camera's, and the heat
/// maps of a larger one would not fit in memory.
const MAX_IMAGE_PX: u32 = 32768;
/// Two cameras whose centres are closer than this (metres) are one camera listed twice.
const SAME_PLACE_M: f64 = 0.01;
/// A camera this many times farther from its nearest other camera than the median camera is
/// from its own is in other units than the rest (millimetres among metres: a thousand).
const FAR_FROM_RIG: f64 = 100.0;

/// What is wrong with `cameras` as a rig, naming the camera: two at one place (the same
/// camera twice: no depth from their views), or one far out of scale with the others (its
/// translation in other units). Cameras are each valid (`Camera::problem`).
pub fn rig_problem(cameras: &[Camera]) -> Option<String> {
    let centres: Vec<DVec3> = cameras.iter().map(Camera::centre).collect();
    for (i, a) in centres.iter().enumerate() {
        for (j, b) in centres.iter().enumerate().skip(i + 1) {
            if (*a - *b).length() < SAME_PLACE_M {
                return Some(format!(
                    "cameras {} and {} stand at one place ({:.1} mm apart): the same camera twice, or a calibration copied; a rig needs cameras at different places",
                    cameras[i].name,
                    cameras[j].name,
                    (*a - *b).length() * 1000.0
                ));
            }
        }
    }
    // Each camera's distance to its nearest other camera: a camera in millimetres among ones
    // in metres stands a thousand times further from all of them.
    if cameras.len() >= 3 {
        let nearest: Vec<f64> = (0..centres.len()).map(|i| (0..centres.len()).filter(|&j| j != i).map(|j| (centres[i] - centres[j]).length()).fold(f64::INFINITY, f64::min)).collect();
        let mut sorted = nearest.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        if let Some(k) = (0..cameras.len()).max_by(|&a, &b| nearest[a].total_cmp(&nearest[b])).filter(|&k| nearest[k] > FAR_FROM_RIG * median) {
            return Some(format!(
                "camera {} stands {:.1} m from the nearest other camera, the cameras {median:.2} m from theirs (median): is its translation in other units (millimetres)?",
                cameras[k].name, nearest[k]
            ));
        }
    }
    None
}

/// A ray in world coordinates with a unit direction.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub origin: DVec3,
    pub dir: DVec3,
}

impl Ray {
    /// How far point `p` is from the ray's line.
    pub fn distance_to(&self, p: DVec3) -> f64 {
        (p - self.origin).cross(self.dir).length()
    }
}

impl Camera {
    /// What is wrong with this camera as a calibration, if anything: values not finite, a
    /// focal length or image size that is not positive, a rotation that is not one (rows
    /// orthonormal to 1e-3, determinant +1), a principal point far outside the image.
    pub fn problem(&self) -> Option<String> {
        let values = [self.fx, self.fy, self.cx, self.cy].into_iter().chain(self.dist).chain(self.rotation.concat()).chain(self.translation);
        if values.into_iter().any(|v| !v.is_finite()) {
            return Some("a value is not finite".into());
        }
        if !(self.fx > 0.0 && self.fy > 0.0) {
            return Some(format!("focal lengths must be positive, got fx {} fy {}", self.fx, self.fy));
        }
        if self.width == 0 || self.height == 0 || self.width > MAX_IMAGE_PX || self.height > MAX_IMAGE_PX {
            return Some(format!("image size {} x {}: each side must be 1 to {MAX_IMAGE_PX} px", self.width, self.height));
        }
        let (w, h) = (self.width as f64, self.height as f64);
        if self.cx < -w || self.cx > 2.0 * w || self.cy < -h || self.cy > 2.0 * h {
            return Some(format!("principal point ({}, {}) far outside the {} x {} image", self.cx, self.cy, self.width, self.height));
        }
        let r = DMat3::from_cols_array_2d(&self.rotation).transpose();
        let off = (r * r.transpose() - DMat3::IDENTITY).to_cols_array().iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if off > 1e-3 || (r.determinant() - 1.0).abs() > 1e-3 {
            return Some(format!("the rotation is not one (det {:.4}, rows orthonormal to {off:.1e})", r.determinant()));
        }
        None
    }

    /// A distortion-free camera at `eye` looking at `target`, world z up.
    pub fn look_at(name: &str, eye: DVec3, target: DVec3, size: (u32, u32), focal: f64) -> Camera {
        let z = (target - eye).normalize();
        let x = z.cross(DVec3::Z).normalize();
        let y = z.cross(x);
        let r = DMat3::from_cols(x, y, z).transpose();
        let t = -(r * eye);
        Camera {
            name: name.to_string(),
            width: size.0,
            height: size.1,
            fx: focal,
            fy: focal,
            cx: size.0 as f64 / 2.0,
            cy: size.1 as f64 / 2.0,
            dist: [0.0; 5],
            rotation: [r.row(0).into(), r.row(1).into(), r.row(2).into()],
            translation: t.into(),
        }
    }

    pub fn r(&self) -> DMat3 {
        DMat3::from_cols_array_2d(&self.rotation).transpose()
    }

    pub fn t(&self) -> DVec3 {
        DVec3::from(self.translation)
    }

    pub fn centre(&self) -> DVec3 {
        -(self.r().transpose() * self.t())
    }

    pub fn to_camera(&self, x: DVec3) -> DVec3 {
        self.r() * x + self.t()
    }

    /// Apply lens distortion to normalised image coordinates.
    pub fn distort(&self, n: DVec2) -> DVec2 {
        let [k1, k2, p1, p2, k3] = self.dist;
        let r2 = n.x * n.x + n.y * n.y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        DVec2::new(
            n.x * radial + 2.0 * p1 * n.x * n.y + p2 * (r2 + 2.0 * n.x * n.x),
            n.y * radial + p1 * (r2 + 2.0 * n.y * n.y) + 2.0 * p2 * n.x * n.y,
        )
    }

    /// Invert `distort` by fixed-point iteration (OpenCV's undistortPoints method), at most 50
    /// steps. A step that returns its input has reached the fixed point, and every later step
    /// would return it again: stopping there gives the 50 steps' bits (all 50 took 40% of the
    /// time of triangulating Panoptic's hypotheses).
    pub fn undistort(&self, d: DVec2) -> DVec2 {
        if self.dist.iter().all(|&k| k == 0.0) {
            return d;
        }
        let mut n = d;
        for _ in 0..50 {
            let next = self.undistort_step(d, n);
            if next == n {
                break;
            }
            n = next;
        }
        n
    }

    /// One step of `undistort` towards the point `d` distorts from, from the estimate `n`.
    fn undistort_step(&self, d: DVec2, n: DVec2) -> DVec2 {
        let [k1, k2, p1, p2, k3] = self.dist;
        let r2 = n.x * n.x + n.y * n.y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let dx = 2.0 * p1 * n.x * n.y + p2 * (r2 + 2.0 * n.x * n.x);
        let dy = p1 * (r2 + 2.0 * n.y * n.y) + 2.0 * p2 * n.x * n.y;
        DVec2::new((d.x - dx) / radial, (d.y - dy) / radial)
    }

    /// Squared normalised radius beyond which the distortion polynomial is not trusted: 1.5x
    /// the radius of the image corners. Points past it are "outside the image", so that a
    /// polynomial that folds back can never map a far-off point into the picture.
    pub fn max_radius2(&self) -> f64 {
        if self.dist.iter().all(|&k| k == 0.0) {
            return f64::MAX;
        }
        let corners = [(0.0, 0.0), (self.width as f64, 0.0), (0.0, self.height as f64), (self.width as f64, self.height as f64)];
        let r2 = corners
            .iter()
            .map(|&(u, v)| {
                let n = self.undistort(DVec2::new((u - self.cx) / self.fx, (v - self.cy) / self.fy));
                n.length_squared()
            })
            .fold(0.0, f64::max);
        2.25 * r2
    }

    /// Project a world point to pixels; `None` when it is behind the camera or past the
    /// distortion model's valid radius.
    pub fn project(&self, x: DVec3) -> Option<DVec2> {
        let c = self.to_camera(x);
        if c.z < MIN_DEPTH {
            return None;
        }
        let n = DVec2::new(c.x / c.z, c.y / c.z);
        if self.dist.iter().any(|&k| k != 0.0) && n.length_squared() > self.max_radius2() {
            return None;
        }
        let d = self.distort(n);
        Some(DVec2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy))
    }

    pub fn in_image(&self, p: DVec2) -> bool {
        p.x >= 0.0 && p.y >= 0.0 && p.x < self.width as f64 && p.y < self.height as f64
    }

    /// The ray through a pixel, lens distortion undone.
    pub fn ray(&self, p: DVec2) -> Ray {
        let n = self.undistort(DVec2::new((p.x - self.cx) / self.fx, (p.y - self.cy) / self.fy));
        let dir = self.r().transpose() * DVec3::new(n.x, n.y, 1.0);
        Ray { origin: self.centre(), dir: dir.normalize() }
    }

    /// The f32 form the data-term kernel reads.
    pub fn gpu(&self) -> GpuCamera {
        let r = &self.rotation;
        let t = &self.translation;
        let row = |i: usize| [r[i][0] as f32, r[i][1] as f32, r[i][2] as f32, t[i] as f32];
        GpuCamera {
            rt: [row(0), row(1), row(2)],
            intrinsics: [self.fx as f32, self.fy as f32, self.cx as f32, self.cy as f32],
            dist: [self.dist[0] as f32, self.dist[1] as f32, self.dist[2] as f32, self.dist[3] as f32],
            dist_k3_r2max: [self.dist[4] as f32, self.max_radius2() as f32, 0.0, 0.0],
        }
    }
}

/// The camera as the data-term kernel sees it (`struct Camera` in `shaders/data_term.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct GpuCamera {
    /// Rows of [R | t].
    pub rt: [[f32; 4]; 3],
    /// fx, fy, cx, cy.
    pub intrinsics: [f32; 4],
    /// k1, k2, p1, p2.
    pub dist: [f32; 4],
    /// k3, the largest trusted squared normalised radius, padding.
    pub dist_k3_r2max: [f32; 4],
}

impl GpuCamera {
    /// f32 projection, operation for operation the one in `shaders/data_term.wgsl`. Returns
    /// `None` where the shader samples nothing.
    #[inline]
    pub fn project(&self, p: [f32; 3]) -> Option<[f32; 2]> {
        let r = &self.rt;
        let x = r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + r[0][3];
        let y = r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + r[1][3];
        let z = r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + r[2][3];
        if z < MIN_DEPTH as f32 {
            return None;
        }
        let inv_z = 1.0 / z;
        let nx = x * inv_z;
        let ny = y * inv_z;
        let r2 = nx * nx + ny * ny;
        if r2 > self.dist_k3_r2max[1] {
            return None;
        }
        let [k1, k2, p1, p2] = self.dist;
        let k3 = self.dist_k3_r2max[0];
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let dx = nx * radial + 2.0 * p1 * nx * ny + p2 * (r2 + 2.0 * nx * nx);
        let dy = ny * radial + p1 * (r2 + 2.0 * ny * ny) + 2.0 * p2 * nx * ny;
        let [fx, fy, cx, cy] = self.intrinsics;
        Some([fx * dx + cx, fy * dy + cy])
    }
}

/// The point closest (least squares) to all rays; `None` when the rays are (nearly) parallel.
pub fn triangulate(rays: &[Ray]) -> Option<DVec3> {
    if rays.len() < 2 {
        return None;
    }
    let mut a = DMat3::ZERO;
    let mut b = DVec3::ZERO;
    for ray in rays {
        let d = ray.dir;
        let p = DMat3::IDENTITY - DMat3::from_cols(d * d.x, d * d.y, d * d.z);
        a += p;
        b += p * ray.origin;
    }
    // Conditioning: the smallest eigenvalue of A measures how far from parallel the rays are.
    let det = a.determinant();
    if !det.is_finite() || det.abs() < 1e-9 * (rays.len() as f64).powi(3) {
        return None;
    }
    let x = a.inverse() * b;
    x.is_finite().then_some(x)
}

/// Distance between the closest points of two rays (lines).
pub fn ray_distance(a: &Ray, b: &Ray) -> f64 {
    let n = a.dir.cross(b.dir);
    let w = b.origin - a.origin;
    let len = n.length();
    if len < 1e-12 {
        // Parallel: distance from b's origin to line a.
        return (w - a.dir * w.dot(a.dir)).length();
    }
    (w.dot(n) / len).abs()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn distorted_camera() -> Camera {
        let mut c = Camera::look_at("c", DVec3::new(4.0, -3.0, 2.5), DVec3::new(0.0, 0.0, 1.0), (640, 480), 520.0);
        c.dist = [-0.12, 0.03, 0.001, -0.0015, -0.004];
        c.cx = 318.2;
        c.fy = 515.0;
        c
    }

    /// Stopping at the fixed point gives the bits of all 50 steps, over the whole image and
    /// past its corners.
    #[test]
    fn undistort_stops_at_its_fixed_point_with_the_same_bits() {
        let c = distorted_camera();
        let fifty = |d: DVec2| (0..50).fold(d, |n, _| c.undistort_step(d, n));
        for i in -12..=12 {
            for j in -9..=9 {
                let d = DVec2::new(i as f64 * 0.06, j as f64 * 0.06);
                let (a, b) = (c.undistort(d), fifty(d));
                assert_eq!((a.x.to_bits(), a.y.to_bits()), (b.x.to_bits(), b.y.to_bits()), "at {d}");
            }
        }
    }

    #[test]
    fn triangulation_recovers_a_known_point_from_noiseless_rays() {
        let cams: Vec<Camera> = (0..4)
            .map(|i| {
                let a = i as f64 * 1.3;
                let mut c = Camera::look_at("c", DVec3::new(5.0 * a.cos(), 5.0 * a.sin(), 2.0 + 0.3 * i as f64), DVec3::new(0.1, 0.2, 1.0), (640, 480), 500.0);
                c.dist = [-0.1 + 0.02 * i as f64, 0.01, 0.0005, -0.0003, 0.0];
                c
            })
            .collect();
        for x in [DVec3::new(0.3, -0.4, 1.2), DVec3::new(-1.0, 0.7, 0.1), DVec3::new(0.0, 0.0, 1.9)] {
            let rays: Vec<Ray> = cams.iter().map(|c| c.ray(c.project(x).unwrap())).collect();
            for n in 2..=rays.len() {
                let y = triangulate(&rays[..n]).unwrap();
                assert!((y - x).length() < 1e-6, "{n} rays: {y} vs {x}");
            }
            assert!(ray_distance(&rays[0], &rays[1]) < 1e-9);
        }
    }

    #[test]
    fn projection_and_rays_are_inverse_with_distortion() {
        let c = distorted_camera();
        for (u, v) in [(10.0, 12.0), (320.0, 240.0), (600.5, 470.25), (33.0, 400.0)] {
            let ray = c.ray(DVec2::new(u, v));
            for depth in [0.5, 3.0, 20.0] {
                let p = c.project(ray.origin + ray.dir * depth).unwrap();
                assert!((p - DVec2::new(u, v)).length() < 1e-6, "{p} vs ({u}, {v})");
            }
        }
    }

    #[test]
    fn a_point_behind_the_camera_is_never_projected() {
        let c = distorted_camera();
        let forward = c.r().transpose() * DVec3::Z;
        for k in 0..50 {
            let off = DVec3::new((k as f64 * 0.37).sin(), (k as f64 * 0.61).cos(), 0.2) * 3.0;
            let behind = c.centre() - forward * (0.01 + k as f64 * 0.2) + off * 0.01;
            assert!(c.project(behind).is_none());
            assert!(c.gpu().project(behind.as_vec3().into()).is_none());
        }
        // Far off to the side: outside the trusted radius, even though the polynomial would fold back.
        let side = c.centre() + forward * 0.05 + c.r().transpose() * DVec3::X * 10.0;
        assert!(c.project(side).is_none());
    }

    #[test]
    fn f32_projection_matches_f64() {
        let c = distorted_camera();
        let g = c.gpu();
        for k in 0..100 {
            let x = DVec3::new((k as f64 * 0.1).sin(), (k as f64 * 0.3).cos(), 0.02 * k as f64);
            let (a, b) = (c.project(x).unwrap(), g.project(x.as_vec3().into()).unwrap());
            assert!((a.x - b[0] as f64).abs() < 1e-2 && (a.y - b[1] as f64).abs() < 1e-2);
        }
    }
}
