//! The CPU engine: the reference semantics, one file per shader with the same name, each
//! taking the shader's bindings in `@binding` order. Parallel over factors and variables with
//! rayon; every output is computed by one task in a fixed order, so results do not depend on
//! the number of threads.

mod argmax;
mod belief;
mod chain;
mod collision;
mod data_term;
mod limb;
mod pairwise;
mod simd;
mod temporal;

pub use argmax::argmax;
pub use belief::belief;
pub use chain::chain;
pub use collision::collision;
pub use data_term::data_term;
pub use limb::limb;
pub use temporal::temporal;

use super::engine::{Engine, Problem};
pub use super::types::MAX_M;
use super::types::{DataParams, LimbBone, MapInfo, chain_params, collision_params, limb_params, temporal_params, var_params};
use crate::model::camera::GpuCamera;
use crate::crf::Graph;
use crate::error::Result;
use std::ops::Range;

/// Write a factor's new message: `raw` unnormalised, `out` holding the old message.
#[inline(always)]
pub(crate) fn write_message(raw: &[f32], out: &mut [f32], damping: f32) {
    let z = crate::fastmath::log_sum_exp(raw);
    if damping == 0.0 {
        for (o, r) in out.iter_mut().zip(raw) {
            *o = r - z;
        }
        return;
    }
    for (o, r) in out.iter_mut().zip(raw) {
        *o = (1.0 - damping) * (r - z) + damping * *o;
    }
    crate::fastmath::normalise(out);
}

/// Hypotheses of a temporal factor's three variables (prev, mid, next), structure of arrays,
/// relative to the middle variable's first hypothesis: the residual is a small difference of
/// points metres from the origin, and in f32 it would otherwise lose about 3e-7 m, 4e-4 nats of
/// a -1250/m factor.
pub(crate) struct Points {
    pub x: [[f32; MAX_M]; 3],
    pub y: [[f32; MAX_M]; 3],
    pub z: [[f32; MAX_M]; 3],
}

impl Points {
    pub fn of(positions: &[[f32; 4]], m: usize, vars: [usize; 3]) -> Points {
        let mut p = Points { x: [[0.0; MAX_M]; 3], y: [[0.0; MAX_M]; 3], z: [[0.0; MAX_M]; 3] };
        let o = positions[vars[1] * m];
        for (r, &v) in vars.iter().enumerate() {
            for k in 0..m {
                let q = positions[v * m + k];
                p.x[r][k] = q[0] - o[0];
                p.y[r][k] = q[1] - o[1];
                p.z[r][k] = q[2] - o[2];
            }
        }
        p
    }
    /// Point k of a role in every lane.
    #[inline(always)]
    pub fn splat<V: simd::F8>(&self, role: usize, k: usize) -> [V; 3] {
        [V::splat(self.x[role][k]), V::splat(self.y[role][k]), V::splat(self.z[role][k])]
    }
    /// Points i..i + 8 of a role.
    #[inline(always)]
    pub fn load<V: simd::F8>(&self, role: usize, i: usize) -> [V; 3] {
        [V::load(&self.x[role][i..]), V::load(&self.y[role][i..]), V::load(&self.z[role][i..])]
    }
}

/// The temporal factor's squared residual r2 = |s - (q + n) / 2|^2 of 8 triples (prev q, mid s,
/// next n; q and n in either order, the sum is the same), with the operations of
/// `ternary_log_factor` in `common.wgsl`, fused multiply-adds included: (q + n) * 0.5 is exact,
/// so the fused form equals s - (q + n) * 0.5. log f = -coef r^power (power 1 or 2).
#[inline(always)]
pub(crate) fn ternary_residual2<V: simd::F8>(q: [V; 3], s: [V; 3], n: [V; 3]) -> V {
    let half = V::splat(0.5);
    let e: [V; 3] = std::array::from_fn(|i| q[i].add(n[i]).neg_mul_add(half, s[i]));
    e[2].mul_add(e[2], e[1].mul_add(e[1], e[0].mul(e[0])))
}

/// r^power from a `ternary_residual2`: log f = -coef r^power.
#[inline(always)]
pub(crate) fn ternary_root<V: simd::F8, const P1: bool>(r2: V) -> V {
    if P1 { r2.sqrt() } else { r2 }
}

/// Sum of 8 lane accumulators in the fixed order the shaders use.
#[inline(always)]
pub fn lanes(a: [f32; 8]) -> f32 {
    ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]))
}

#[derive(Default)]
pub struct CpuEngine {
    graph: Graph,
    blocks: crate::crf::Blocks,
    params: crate::crf::CrfParams,
    positions: Vec<[f32; 4]>,
    cameras: Vec<GpuCamera>,
    maps: Vec<MapInfo>,
    pf_frames: Vec<u32>,
    joint_cams: Vec<u32>,
    unary: Vec<f32>,
    beliefs: Vec<f32>,
    messages: Vec<f32>,
    separators: Vec<f32>,
    limb_bones: Vec<LimbBone>,
}

impl CpuEngine {
    pub fn new() -> CpuEngine {
        CpuEngine::default()
    }

}

impl Engine for CpuEngine {
    fn backend(&self) -> String {
        format!("cpu ({} threads)", rayon::current_num_threads())
    }

    fn prepare(&mut self, p: &Problem) -> Result<()> {
        self.graph = p.graph.clone();
        self.blocks = p.graph.temporal_blocks(p.params.block_factors());
        self.params = p.params.clone();
        self.positions = p.positions.to_vec();
        self.cameras = p.cameras.to_vec();
        self.maps = p.maps.to_vec();
        self.pf_frames = p.pf_frames.to_vec();
        self.joint_cams = p.joint_cams.to_vec();
        let n = p.graph.num_vars * p.graph.m;
        // NaN until written, as on the GPU: an element no stage wrote cannot pass a comparison.
        self.unary = vec![f32::NAN; n];
        self.beliefs = vec![f32::NAN; n];
        self.messages = vec![0.0; p.graph.num_slots() * p.graph.m];
        self.separators = vec![0.0; 4 * self.blocks.blocks.len() * p.graph.m * p.graph.m];
        self.limb_bones = vec![LimbBone::default(); p.graph.limb.len()];
        Ok(())
    }

    fn data_term(&mut self, vars: Range<usize>, chunk_first_frame: usize, heat: &[f32], frame_stride: usize) -> Result<()> {
        let params = DataParams {
            var_start: vars.start as u32,
            var_count: vars.len() as u32,
            m: self.graph.m as u32,
            joints: crate::model::body::NUM_JOINTS as u32,
            chunk_first_frame: chunk_first_frame as u32,
            frame_stride: frame_stride as u32,
            floor: self.params.data_floor,
            cameras: self.cameras.len() as u32,
        };
        data_term(&params, &self.cameras, &self.maps, &self.pf_frames, &self.joint_cams, &self.positions, heat, &mut self.unary);
        Ok(())
    }

    fn set_unary(&mut self, unary: &[f32]) -> Result<()> {
        if unary.len() != self.unary.len() {
            return Err(crate::Error::Config(format!("{} data-term values for {} variable states", unary.len(), self.unary.len())));
        }
        self.unary.copy_from_slice(unary);
        Ok(())
    }

    fn reset_messages(&mut self) -> Result<()> {
        let v = -(self.graph.m as f32).ln();
        self.messages.iter_mut().for_each(|x| *x = v);
        self.separators.iter_mut().for_each(|x| *x = 0.0);
        Ok(())
    }

    fn beliefs(&mut self, vars: Range<usize>) -> Result<()> {
        belief(&var_params(&self.graph, vars), &self.graph.incoming, &self.unary, &self.messages, &mut self.beliefs);
        Ok(())
    }

    fn temporal(&mut self, factors: Range<usize>) -> Result<()> {
        let p = temporal_params(&self.graph, &self.params, factors);
        temporal(&p, &self.graph.temporal, &self.positions, &self.beliefs, &mut self.messages);
        Ok(())
    }

    fn collision(&mut self, factors: Range<usize>) -> Result<()> {
        let p = collision_params(&self.graph, &self.params, factors);
        collision(&p, &self.graph.collision, &self.positions, &self.beliefs, &mut self.messages);
        Ok(())
    }

    fn limb(&mut self, factors: Range<usize>) -> Result<()> {
        let p = limb_params(&self.graph, &self.params, factors);
        limb(&p, &self.graph.limb, &self.limb_bones, &self.positions, &self.beliefs, &mut self.messages);
        Ok(())
    }

    fn set_limb_bones(&mut self, bones: &[LimbBone]) -> Result<()> {
        if bones.len() != self.limb_bones.len() {
            return Err(crate::Error::Config(format!("{} bone shapes for {} limb factors", bones.len(), self.limb_bones.len())));
        }
        self.limb_bones.copy_from_slice(bones);
        Ok(())
    }

    fn chain(&mut self, side: crate::crf::Side, parity: u32) -> Result<()> {
        let p = chain_params(&self.graph, &self.params, &self.blocks, self.blocks.side(side), parity);
        chain(&p, &self.blocks, &self.positions, &self.unary, &self.graph.incoming, &mut self.messages, &mut self.separators);
        Ok(())
    }

    fn argmax(&mut self) -> Result<(Vec<u32>, Vec<[f32; 4]>)> {
        let n = self.graph.num_vars;
        let (mut ch, mut est) = (vec![0u32; n], vec![[0.0f32; 4]; n]);
        argmax(&var_params(&self.graph, 0..n), &self.positions, &self.beliefs, &mut ch, &mut est);
        Ok((ch, est))
    }

    fn read_beliefs(&mut self) -> Result<Vec<f32>> {
        Ok(self.beliefs.clone())
    }
    fn read_unary(&mut self) -> Result<Vec<f32>> {
        Ok(self.unary.clone())
    }
    fn read_messages(&mut self) -> Result<Vec<f32>> {
        Ok(self.messages.clone())
    }
    fn finish(&mut self) -> Result<()> {
        Ok(())
    }
}
