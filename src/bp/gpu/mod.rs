//! The GPU engine: the same stages as the CPU engine, as WGSL compute kernels through wgpu,
//! batched over all people, joints and frames. Calls record dispatches; they are submitted
//! together when the host needs a result (`finish`, a readback, an upload), so a BP run is a
//! handful of submissions, not one per dispatch. One file per shader, same name.

mod argmax;
mod belief;
mod chain;
mod collision;
mod data_term;
mod temporal;

use super::engine::{Engine, Problem};
use super::types::{BpParams, DataParams};
use crate::crf::{CrfParams, Graph};
use crate::error::{Error, Result};
use crate::gpu::Gpu;
use std::ops::Range;
use wgpu::util::DeviceExt;

const COMMON: &str = include_str!("../../../shaders/common.wgsl");
const WG: u32 = 64;
/// Uniforms of recorded dispatches live in one buffer, one aligned slot each.
const PARAM_SLOT: u64 = 256;

/// A compiled kernel: `shaders/<name>.wgsl` with `common.wgsl` in front.
pub(crate) struct Kernel {
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    name: &'static str,
}

/// The full source of a stage's shader, as compiled (also what the naga tests validate).
pub fn shader_source(stage_source: &str) -> String {
    format!("{COMMON}\n{stage_source}")
}

impl Kernel {
    fn new(gpu: &Gpu, name: &'static str, source: &str) -> Result<Kernel> {
        gpu.scoped(&format!("compiling shaders/{name}.wgsl"), || {
            let module = gpu.device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(name),
                source: wgpu::ShaderSource::Wgsl(shader_source(source).into()),
            });
            let pipeline = gpu.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(name),
                layout: None,
                module: &module,
                entry_point: Some("main"),
                compilation_options: Default::default(),
                cache: None,
            });
            let layout = pipeline.get_bind_group_layout(0);
            Kernel { pipeline, layout, name }
        })
    }
}

struct Kernels {
    data_term: Kernel,
    temporal: Kernel,
    chain: Kernel,
    collision: Kernel,
    belief: Kernel,
    argmax: Kernel,
}

/// Device buffers of one problem.
struct Buffers {
    cameras: wgpu::Buffer,
    maps: wgpu::Buffer,
    pfs: wgpu::Buffer,
    positions: wgpu::Buffer,
    unary: wgpu::Buffer,
    beliefs: wgpu::Buffer,
    messages: wgpu::Buffer,
    temporal: wgpu::Buffer,
    /// `crf::Blocks`: the blocks, then their variables, as u32.
    block_table: wgpu::Buffer,
    separators: wgpu::Buffer,
    /// Per-workgroup working memory of the chain kernel, `chain_per_dispatch` regions.
    chain_scratch: wgpu::Buffer,
    collision: wgpu::Buffer,
    incoming: wgpu::Buffer,
    chosen: wgpu::Buffer,
    estimate: wgpu::Buffer,
    heat: Option<wgpu::Buffer>,
}

#[derive(Clone, Copy)]
enum Stage {
    DataTerm,
    Temporal,
    Chain,
    Collision,
    Belief,
    Argmax,
}

struct Dispatch {
    stage: Stage,
    params: Vec<u8>,
    workgroups: (u32, u32),
}

/// Splits of work that stay inside the adapter's limits; tests set them small to force chunking.
#[derive(Clone, Copy, Debug)]
pub struct ChunkLimits {
    /// Workgroups per dispatch dimension.
    pub max_workgroups: u32,
    /// Bytes of heat maps per upload.
    pub max_heat_bytes: u64,
}

pub struct GpuEngine {
    gpu: Gpu,
    kernels: Kernels,
    limits: ChunkLimits,
    graph: Graph,
    params: CrfParams,
    n_cameras: u32,
    bufs: Option<Buffers>,
    pending: Vec<Dispatch>,
    blocks: crate::crf::Blocks,
    /// Floats of chain scratch per workgroup, and blocks per chain dispatch.
    chain_stride: usize,
    chain_per_dispatch: usize,
    /// The temporal kernel's inner sums (6 M^2 floats per workgroup), made on its first use:
    /// only the flooding schedule runs it.
    temporal_scratch: Option<wgpu::Buffer>,
    temporal_per_dispatch: usize,
}

/// Chain scratch is allocated for at most this many bytes (fewer blocks per dispatch beyond).
const CHAIN_SCRATCH_BYTES: u64 = 256 << 20;
/// The same for the temporal kernel's scratch (fewer factors per dispatch beyond).
const TEMPORAL_SCRATCH_BYTES: u64 = 64 << 20;

/// Loop iterations lavapipe allows one shader invocation, all its loops together (Mesa's
/// LP_MAX_TGSI_LOOP_ITERATIONS): past them every loop runs once and stops, without an error.
/// The kernels keep each dispatch's invocations under half of it (docs/DESIGN.md).
const LAVAPIPE_LOOP_LIMIT: usize = 65535;

/// Chain steps (`chain.wgsl`: chain_step) per dispatch for blocks of at most `vars` variables
/// of `m` states: an invocation's loop iterations in one step are at most those of its share
/// of the M^2 entries (two log-sum-exp passes of m / 8 iterations, the shift), of the phi
/// rows (6 m per variable), one message (8 m) and a workgroup maximum.
pub fn chain_steps_per_dispatch(m: usize, vars: usize) -> usize {
    let wg = WG as usize;
    let per_step = (m * m).div_ceil(wg) * (m / 4 + 2) + vars.div_ceil(wg) * 6 * m + 8 * m + 4 * wg;
    (LAVAPIPE_LOOP_LIMIT / 2 / per_step).max(1)
}

/// A clear error when a buffer of `bytes` would exceed the adapter's binding limit.
fn check_binding(gpu: &Gpu, label: &str, bytes: u64) -> Result<()> {
    let limit = gpu.limits.max_storage_buffer_binding_size as u64;
    if bytes > limit {
        return Err(Error::Gpu(format!(
            "the {label} buffer needs {} MiB but {} binds at most {} MiB per buffer; use a shorter --window, fewer --hypotheses, or --backend cpu",
            bytes >> 20,
            gpu.info.name,
            limit >> 20
        )));
    }
    Ok(())
}

fn storage(gpu: &Gpu, label: &str, bytes: &[u8], writable: bool) -> Result<wgpu::Buffer> {
    check_binding(gpu, label, bytes.len() as u64)?;
    // Zero-sized bindings are invalid: keep at least one element.
    let data: Vec<u8> = if bytes.is_empty() { vec![0; 16] } else { bytes.to_vec() };
    let mut usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST;
    if !writable {
        usage -= wgpu::BufferUsages::COPY_SRC;
    }
    Ok(gpu.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents: &data, usage }))
}

/// A zero-filled storage buffer of `bytes` (at least 16), within the binding limit.
fn zeroed(gpu: &Gpu, label: &str, bytes: u64) -> Result<wgpu::Buffer> {
    check_binding(gpu, label, bytes)?;
    let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
    Ok(gpu.device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size: bytes.max(16), usage, mapped_at_creation: false }))
}

impl GpuEngine {
    /// Open the adapter chosen from the environment and compile the kernels.
    pub fn new() -> Result<GpuEngine> {
        let gpu = Gpu::open()?;
        let limits = ChunkLimits {
            max_workgroups: gpu.limits.max_compute_workgroups_per_dimension,
            max_heat_bytes: gpu.limits.max_storage_buffer_binding_size as u64,
        };
        let kernels = Kernels {
            data_term: Kernel::new(&gpu, "data_term", data_term::SOURCE)?,
            temporal: Kernel::new(&gpu, "temporal", temporal::SOURCE)?,
            chain: Kernel::new(&gpu, "chain", chain::SOURCE)?,
            collision: Kernel::new(&gpu, "collision", collision::SOURCE)?,
            belief: Kernel::new(&gpu, "belief", belief::SOURCE)?,
            argmax: Kernel::new(&gpu, "argmax", argmax::SOURCE)?,
        };
        Ok(GpuEngine { gpu, kernels, limits, graph: Graph::default(), params: CrfParams::default(), n_cameras: 0, bufs: None, pending: Vec::new(), blocks: Default::default(), chain_stride: 0, chain_per_dispatch: 0, temporal_scratch: None, temporal_per_dispatch: 0 })
    }

    /// Use smaller chunks than the adapter allows (for tests of the chunking itself).
    pub fn with_limits(mut self, max_workgroups: u32, max_heat_bytes: u64) -> GpuEngine {
        self.limits.max_workgroups = max_workgroups.clamp(1, self.limits.max_workgroups);
        self.limits.max_heat_bytes = max_heat_bytes.clamp(1, self.limits.max_heat_bytes);
        self
    }

    pub fn adapter_name(&self) -> &str {
        &self.gpu.info.name
    }

    /// A software rasteriser's adapter (lavapipe, llvmpipe, WARP): CPU code, for tests.
    pub fn is_software(&self) -> bool {
        self.gpu.info.device_type == format!("{:?}", wgpu::DeviceType::Cpu)
    }

    fn bufs(&self) -> Result<&Buffers> {
        self.bufs.as_ref().ok_or_else(|| Error::Gpu("the GPU engine was used before prepare()".into()))
    }

    fn record(&mut self, stage: Stage, params: &[u8], workgroups: (u32, u32)) {
        if workgroups.0 > 0 && workgroups.1 > 0 {
            self.pending.push(Dispatch { stage, params: params.to_vec(), workgroups });
        }
    }

    /// Record `stage` over `items`, one workgroup per item, in dispatches of at most
    /// `max_workgroups`.
    fn record_per_item(&mut self, stage: Stage, items: Range<usize>, base: BpParams) {
        self.record_in_dispatches(stage, items, base, self.limits.max_workgroups as usize, (1, 1));
    }

    /// `record_per_item` in dispatches of at most `step` items (a scratch buffer's regions),
    /// each group of items running its `steps.0` steps (params.step_begin .. step_end) in
    /// dispatches of `steps.1`, the steps of a group before the next group's.
    fn record_in_dispatches(&mut self, stage: Stage, items: Range<usize>, base: BpParams, step: usize, steps: (usize, usize)) {
        let mut s = items.start;
        while s < items.end {
            let n = step.min(items.end - s);
            for step_begin in (0..steps.0).step_by(steps.1.max(1)) {
                let step_end = (step_begin + steps.1).min(steps.0);
                let p = BpParams { start: s as u32, count: n as u32, step_begin: step_begin as u32, step_end: step_end as u32, ..base };
                self.record(stage, bytemuck::bytes_of(&p), (n as u32, 1));
            }
            s += n;
        }
    }

    /// Record `stage` over variables `vars`, one invocation per variable.
    fn record_per_var(&mut self, stage: Stage, vars: Range<usize>, base: BpParams) {
        let step = self.limits.max_workgroups as usize * WG as usize;
        let mut s = vars.start;
        while s < vars.end {
            let n = step.min(vars.end - s);
            let p = BpParams { start: s as u32, count: n as u32, ..base };
            self.record(stage, bytemuck::bytes_of(&p), ((n as u32).div_ceil(WG), 1));
            s += n;
        }
    }

    fn bind_group(&self, stage: Stage, arena: &wgpu::Buffer, slot: u64, size: u64) -> Result<wgpu::BindGroup> {
        let b = self.bufs()?;
        let uniform = wgpu::BindingResource::Buffer(wgpu::BufferBinding { buffer: arena, offset: slot * PARAM_SLOT, size: wgpu::BufferSize::new(size) });
        // Buffers in `@binding` order after the uniform.
        let rest: Vec<&wgpu::Buffer> = match stage {
            Stage::DataTerm => {
                let heat = b.heat.as_ref().ok_or_else(|| Error::Gpu("data term dispatched before its heat maps".into()))?;
                vec![&b.cameras, &b.maps, &b.pfs, &b.positions, heat, &b.unary]
            }
            Stage::Temporal => {
                let scratch = self.temporal_scratch.as_ref().ok_or_else(|| Error::Gpu("temporal kernel dispatched before its scratch".into()))?;
                vec![&b.temporal, &b.positions, &b.beliefs, &b.messages, scratch]
            }
            Stage::Chain => vec![&b.block_table, &b.positions, &b.unary, &b.incoming, &b.messages, &b.separators, &b.chain_scratch],
            Stage::Collision => vec![&b.collision, &b.positions, &b.beliefs, &b.messages],
            Stage::Belief => vec![&b.incoming, &b.unary, &b.messages, &b.beliefs],
            Stage::Argmax => vec![&b.positions, &b.beliefs, &b.chosen, &b.estimate],
        };
        let kernel = self.kernel(stage);
        let mut entries = vec![wgpu::BindGroupEntry { binding: 0, resource: uniform }];
        for (i, buf) in rest.iter().enumerate() {
            entries.push(wgpu::BindGroupEntry { binding: i as u32 + 1, resource: buf.as_entire_binding() });
        }
        Ok(self.gpu.device.create_bind_group(&wgpu::BindGroupDescriptor { label: Some(kernel.name), layout: &kernel.layout, entries: &entries }))
    }

    fn kernel(&self, stage: Stage) -> &Kernel {
        match stage {
            Stage::DataTerm => &self.kernels.data_term,
            Stage::Temporal => &self.kernels.temporal,
            Stage::Chain => &self.kernels.chain,
            Stage::Collision => &self.kernels.collision,
            Stage::Belief => &self.kernels.belief,
            Stage::Argmax => &self.kernels.argmax,
        }
    }

    /// Submit every recorded dispatch, in order, in one command buffer.
    fn flush(&mut self) -> Result<()> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let pending = std::mem::take(&mut self.pending);
        let mut arena_bytes = vec![0u8; pending.len() * PARAM_SLOT as usize];
        for (i, d) in pending.iter().enumerate() {
            arena_bytes[i * PARAM_SLOT as usize..][..d.params.len()].copy_from_slice(&d.params);
        }
        self.gpu.scoped("running the BP kernels", || -> Result<()> {
            let arena = self.gpu.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("dispatch params"),
                contents: &arena_bytes,
                usage: wgpu::BufferUsages::UNIFORM,
            });
            let groups: Vec<wgpu::BindGroup> =
                pending.iter().enumerate().map(|(i, d)| self.bind_group(d.stage, &arena, i as u64, d.params.len() as u64)).collect::<Result<_>>()?;
            let mut enc = self.gpu.device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                for (d, g) in pending.iter().zip(&groups) {
                    pass.set_pipeline(&self.kernel(d.stage).pipeline);
                    pass.set_bind_group(0, g, &[]);
                    pass.dispatch_workgroups(d.workgroups.0, d.workgroups.1, 1);
                }
            }
            self.gpu.queue.submit([enc.finish()]);
            Ok(())
        })?
    }

    fn read_f32(&mut self, which: fn(&Buffers) -> &wgpu::Buffer, n: usize) -> Result<Vec<f32>> {
        self.flush()?;
        let bytes = self.gpu.read(which(self.bufs()?), (n * 4) as u64)?;
        Ok(bytemuck::cast_slice(&bytes).to_vec())
    }
}

impl Engine for GpuEngine {
    fn backend(&self) -> String {
        format!("gpu ({}, {})", self.gpu.info.name, self.gpu.info.backend)
    }

    fn prepare(&mut self, p: &Problem) -> Result<()> {
        self.pending.clear();
        self.temporal_scratch = None;
        let g = p.graph;
        self.graph = g.clone();
        self.params = p.params.clone();
        self.n_cameras = p.cameras.len() as u32;
        let n = g.num_vars * g.m;
        // Outputs start as NaN (argmax as u32::MAX): an element a kernel never wrote cannot pass.
        let nans: Vec<u8> = bytemuck::cast_slice(&vec![f32::NAN; n]).to_vec();
        let unset: Vec<u8> = bytemuck::cast_slice(&vec![u32::MAX; g.num_vars]).to_vec();
        let nan_vars: Vec<u8> = bytemuck::cast_slice(&vec![f32::NAN; 4 * g.num_vars]).to_vec();
        self.blocks = g.temporal_blocks(p.params.block_factors());
        let mm = g.m * g.m;
        let blocks = &self.blocks;
        let mut table: Vec<u32> = blocks.blocks.iter().flatten().copied().collect();
        table.extend(blocks.vars.iter().flatten());
        self.chain_stride = (blocks.max_vars + 1) * mm + blocks.max_vars * g.m;
        let region_bytes = (self.chain_stride * 4) as u64;
        let binding = self.gpu.limits.max_storage_buffer_binding_size as u64;
        if !blocks.blocks.is_empty() && region_bytes > binding {
            return Err(Error::Gpu(format!(
                "a temporal block of {} frames needs {} MiB of GPU scratch but {} binds at most {} MiB per buffer; use --schedule parallel, a shorter --window, or fewer --hypotheses",
                blocks.max_vars,
                region_bytes >> 20,
                self.gpu.info.name,
                binding >> 20
            )));
        }
        let fit = (CHAIN_SCRATCH_BYTES.min(binding) / region_bytes.max(1)).max(1) as usize;
        self.chain_per_dispatch = fit.min(self.limits.max_workgroups as usize).min(blocks.blocks.len()).max(1);
        let (scratch_bytes, sep_bytes) = (self.chain_per_dispatch as u64 * region_bytes, (4 * blocks.blocks.len() * mm * 4) as u64);
        let gpu = &self.gpu;
        let bufs = gpu.scoped("allocating GPU buffers", || -> Result<Buffers> {
            Ok(Buffers {
                cameras: storage(gpu, "cameras", bytemuck::cast_slice(p.cameras), false)?,
                maps: storage(gpu, "heat-map layout", bytemuck::cast_slice(p.maps), false)?,
                pfs: storage(gpu, "person-frame", bytemuck::cast_slice(p.pfs), false)?,
                positions: storage(gpu, "hypothesis", bytemuck::cast_slice(p.positions), false)?,
                unary: storage(gpu, "data-term", &nans, true)?,
                beliefs: storage(gpu, "belief", &nans, true)?,
                messages: storage(gpu, "message", &vec![0u8; g.num_slots() * g.m * 4], true)?,
                temporal: storage(gpu, "temporal-factor", bytemuck::cast_slice(&g.temporal), false)?,
                block_table: storage(gpu, "temporal-block", bytemuck::cast_slice(&table), false)?,
                separators: zeroed(gpu, "separator", sep_bytes)?,
                chain_scratch: zeroed(gpu, "chain scratch", scratch_bytes)?,
                collision: storage(gpu, "collision-factor", bytemuck::cast_slice(&g.collision), false)?,
                incoming: storage(gpu, "incoming-slot", bytemuck::cast_slice(&g.incoming), false)?,
                chosen: storage(gpu, "argmax", &unset, true)?,
                estimate: storage(gpu, "estimate", &nan_vars, true)?,
                heat: None,
            })
        })??;
        self.bufs = Some(bufs);
        Ok(())
    }

    fn data_term(&mut self, vars: Range<usize>, chunk_first_frame: usize, heat: &[f32], frame_stride: usize) -> Result<()> {
        let frames = heat.len() / frame_stride.max(1);
        let per_upload = ((self.limits.max_heat_bytes / (frame_stride as u64 * 4).max(1)) as usize).max(1);
        if per_upload == 0 || frame_stride as u64 * 4 > self.limits.max_heat_bytes {
            return Err(Error::Gpu(format!("one frame of heat maps ({} MiB) exceeds the adapter's binding limit", (frame_stride * 4) >> 20)));
        }
        let mut f0 = 0;
        while f0 < frames {
            let f1 = (f0 + per_upload).min(frames);
            let (a, b) = (self.graph.frame_vars[chunk_first_frame + f0], self.graph.frame_vars[chunk_first_frame + f1]);
            let sub = a.max(vars.start)..b.min(vars.end);
            if !sub.is_empty() {
                self.flush()?;
                let data = &heat[f0 * frame_stride..f1 * frame_stride];
                let buf = storage(&self.gpu, "heat-map", bytemuck::cast_slice(data), false)?;
                self.bufs.as_mut().unwrap().heat = Some(buf);
                let m = self.graph.m;
                let step = (self.limits.max_workgroups as usize * WG as usize / m).max(1);
                let mut s = sub.start;
                while s < sub.end {
                    let n = step.min(sub.end - s);
                    let p = DataParams {
                        var_start: s as u32,
                        var_count: n as u32,
                        m: m as u32,
                        joints: crate::body::NUM_JOINTS as u32,
                        chunk_first_frame: (chunk_first_frame + f0) as u32,
                        frame_stride: frame_stride as u32,
                        floor: self.params.data_floor,
                        cameras: self.n_cameras,
                    };
                    self.record(Stage::DataTerm, bytemuck::bytes_of(&p), (((n * m) as u32).div_ceil(WG), 1));
                    s += n;
                }
                self.flush()?;
            }
            f0 = f1;
        }
        Ok(())
    }

    fn set_unary(&mut self, unary: &[f32]) -> Result<()> {
        if unary.len() != self.graph.num_vars * self.graph.m {
            return Err(Error::Config(format!("{} data-term values for {} variable states", unary.len(), self.graph.num_vars * self.graph.m)));
        }
        self.flush()?;
        self.gpu.queue.write_buffer(&self.bufs()?.unary, 0, bytemuck::cast_slice(unary));
        Ok(())
    }

    fn reset_messages(&mut self) -> Result<()> {
        self.flush()?;
        let v = -(self.graph.m as f32).ln();
        let n = self.graph.num_slots() * self.graph.m;
        if n > 0 {
            let data = vec![v; n];
            self.gpu.queue.write_buffer(&self.bufs()?.messages, 0, bytemuck::cast_slice(&data));
        }
        let seps = 4 * self.blocks.blocks.len() * self.graph.m * self.graph.m;
        if seps > 0 {
            self.gpu.queue.write_buffer(&self.bufs()?.separators, 0, bytemuck::cast_slice(&vec![0.0f32; seps]));
        }
        Ok(())
    }

    fn beliefs(&mut self, vars: Range<usize>) -> Result<()> {
        let p = super::cpu::var_params(&self.graph, 0..0);
        self.record_per_var(Stage::Belief, vars, p);
        Ok(())
    }

    fn temporal(&mut self, factors: Range<usize>) -> Result<()> {
        let stride = 6 * self.graph.m * self.graph.m;
        if self.temporal_scratch.is_none() {
            let region_bytes = (stride * 4) as u64;
            let fit = (TEMPORAL_SCRATCH_BYTES.min(self.gpu.limits.max_storage_buffer_binding_size as u64) / region_bytes).max(1) as usize;
            self.temporal_per_dispatch = fit.min(self.limits.max_workgroups as usize).min(self.graph.temporal.len()).max(1);
            let bytes = self.temporal_per_dispatch as u64 * region_bytes;
            let gpu = &self.gpu;
            self.temporal_scratch = Some(gpu.scoped("allocating GPU buffers", || zeroed(gpu, "temporal scratch", bytes))??);
        }
        let base = BpParams { scratch_stride: stride as u32, ..super::cpu::temporal_params(&self.graph, &self.params, 0..0) };
        self.record_in_dispatches(Stage::Temporal, factors, base, self.temporal_per_dispatch, (1, 1));
        Ok(())
    }

    fn collision(&mut self, factors: Range<usize>) -> Result<()> {
        let p = super::cpu::collision_params(&self.graph, &self.params, 0..0);
        self.record_per_item(Stage::Collision, factors, p);
        Ok(())
    }

    fn chain(&mut self, side: crate::crf::Side, parity: u32) -> Result<()> {
        let blocks = self.blocks.side(side);
        let base = BpParams { scratch_stride: self.chain_stride as u32, ..super::cpu::chain_params(&self.graph, &self.params, &self.blocks, 0..0, parity) };
        let steps = (2 * self.blocks.max_vars).saturating_sub(1);
        let per = chain_steps_per_dispatch(self.graph.m, self.blocks.max_vars);
        self.record_in_dispatches(Stage::Chain, blocks, base, self.chain_per_dispatch, (steps, per));
        Ok(())
    }

    fn argmax(&mut self) -> Result<(Vec<u32>, Vec<[f32; 4]>)> {
        let n = self.graph.num_vars;
        let p = super::cpu::var_params(&self.graph, 0..0);
        self.record_per_var(Stage::Argmax, 0..n, p);
        let chosen: Vec<u32> = self.read_f32(|b| &b.chosen, n)?.into_iter().map(f32::to_bits).collect();
        let estimate = self.read_f32(|b| &b.estimate, 4 * n)?.chunks_exact(4).map(|e| [e[0], e[1], e[2], e[3]]).collect();
        Ok((chosen, estimate))
    }

    fn read_beliefs(&mut self) -> Result<Vec<f32>> {
        self.read_f32(|b| &b.beliefs, self.graph.num_vars * self.graph.m)
    }
    fn read_unary(&mut self) -> Result<Vec<f32>> {
        self.read_f32(|b| &b.unary, self.graph.num_vars * self.graph.m)
    }
    fn read_messages(&mut self) -> Result<Vec<f32>> {
        self.read_f32(|b| &b.messages, self.graph.num_slots() * self.graph.m)
    }
    fn finish(&mut self) -> Result<()> {
        self.flush()?;
        self.gpu.wait()
    }
}
