//! `posefuse reconstruct`: the main job. The library reconstructs and summarises; this prints.

use super::{InputArgs, MethodArgs, reconstruct_shown};
use anyhow::Result;
use clap::Args;
use posefuse::bp::Backend;
use posefuse::output::outputs::Outputs;
use posefuse::output::report::Summary;
use std::path::PathBuf;

#[derive(Args)]
pub struct ReconstructArgs {
    #[command(flatten)]
    input: InputArgs,
    #[command(flatten)]
    method: MethodArgs,
    /// Where to write poses.json (default: in --out-dir).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Which files to write into --out-dir, comma-separated: json (poses.json), csv (Anipose's
    /// columns), trc (OpenSim markers, one file per person), c3d (C3D markers, per person),
    /// bvh (a skeleton with rotations, per person: Blender, MotionBuilder, Unity), html
    /// (viewer.html: plays the reconstruction in a browser). Formats in src/output/export.rs.
    #[arg(long, default_value = "json")]
    export: posefuse::output::export::Exports,
    /// The world's up axis: the CRF's shins rise towards it (--shin-rise), and the exports
    /// written y up (trc, c3d, bvh, html) turn it to +y. auto: the floor's normal from the
    /// feet, else the torsos' axis; or x, y, z, -x, -y, -z.
    #[arg(long, default_value = "auto", allow_hyphen_values = true)]
    up: posefuse::output::up::UpChoice,
    /// Folder of the exports.
    #[arg(long, default_value = "posefuse-out")]
    out_dir: PathBuf,
    /// Write joints whose confidence is below this as gaps (null in JSON, NaN in CSV and TRC)
    /// rather than as the priors' guess; a joint no camera saw has confidence 0.
    #[arg(long, default_value_t = 0.0)]
    min_confidence: f32,
    /// Write pictures of the skeletons projected onto every camera's heat maps into this
    /// folder (frame_<n>.png, the cameras side by side, one colour per person).
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// With --overlay: one picture every N frames.
    #[arg(long, default_value_t = 10)]
    overlay_every: usize,
    /// With --overlay: draw on the video's own frames from this folder (one sub-folder per
    /// camera, one numbered PNG/JPEG per frame) instead of the heat maps.
    #[arg(long, requires = "overlay")]
    overlay_images: Option<PathBuf>,
    /// The number in the name of frame 0's image (ffmpeg's %06d starts at 1).
    #[arg(long, default_value_t = 1)]
    overlay_image_start: usize,
    /// Print the summary as one JSON object on stdout instead of a table.
    #[arg(long)]
    json: bool,
    /// Worker threads of the CPU engine (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Which engine runs the data term and BP: gpu, cpu, or auto (the GPU on a hardware
    /// adapter, else the CPU with a notice saying why). WGPU_BACKEND and WGPU_ADAPTER_NAME pick
    /// the adapter.
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    backend: Backend,
}

pub fn run(a: ReconstructArgs) -> Result<()> {
    if let Some(t) = a.threads {
        super::set_threads(t)?;
    }
    let json = a.json;
    let summary = reconstruct(a)?;
    if json {
        println!("{}", summary.to_json());
    } else {
        print_table(&summary);
    }
    Ok(())
}

impl ReconstructArgs {
    /// What the run reads, and the folders it writes as a whole and the files it names on
    /// their own (`--out`): what `batch` compares between entries before any runs.
    pub fn paths(&self) -> (posefuse::output::outputs::InputPaths, Vec<PathBuf>) {
        let mut inputs = self.input.input().paths();
        inputs.folders.extend(self.overlay_images.clone());
        let written = std::iter::once(self.out_dir.clone()).chain(self.overlay.clone()).chain(self.out.clone()).collect();
        (inputs, written)
    }
}

/// The run `a` asks for, its files written: its summary.
pub fn reconstruct(a: ReconstructArgs) -> Result<Summary> {
    // Every output path is checked before anything is computed, and the files are renamed
    // into place together at the end (output::outputs): a run that fails leaves the old ones.
    let (inputs, _) = a.paths();
    let mut outputs = Outputs::new(&inputs);
    outputs.own(&a.out_dir)?;
    for p in &posefuse::output::export::fixed_paths(&a.out_dir, a.out.as_deref(), a.export) {
        outputs.check(p, false)?;
    }
    if let Some(dir) = &a.overlay {
        outputs.own(dir)?;
        posefuse::output::overlay::check_every(a.overlay_every)?;
    }
    let scene = a.input.open()?;
    let mut cfg = a.method.config(scene.fps);
    cfg.min_confidence = a.min_confidence;
    cfg.up = a.up;
    cfg.check()?;
    let images = a.overlay_images.as_deref().map(|d| posefuse::output::overlay::Frames::scan(d, scene.cameras.len(), a.overlay_image_start)).transpose()?;
    let mut engine = posefuse::bp::open_engine(a.backend)?;
    let rec = reconstruct_shown(&scene, &cfg, engine.as_mut(), a.json, "")?;
    if let posefuse::output::up::UpChoice::Axis(given) = a.up {
        // A given up the people's torsos contradict is most likely the wrong sign or axis (a
        // y-down world's "y"): the shins were held to it, so say so.
        if let Some(seen) = posefuse::output::up::detect(&rec.poses) {
            let deg = glam::DVec3::from(seen.axis).angle_between(given).to_degrees();
            if deg > posefuse::output::up::GIVEN_VS_DETECTED_DEG {
                log::warn!("--up {} is {deg:.0} degrees from the up the reconstruction shows ({seen}); the CRF's shins and the y-up exports follow --up", a.up);
            }
        }
    }
    let evidence = a.export.csv.then(|| posefuse::eval::motion::joint_evidence(&scene, &rec.poses, posefuse::evidence::MIN_EVIDENCE_SCORE));
    // Only the y-up exports need to know which way is up.
    let up = a.export.need_up().then(|| posefuse::output::up::resolve(a.up, &rec.poses));
    let what = posefuse::output::export::Reconstructed { poses: &rec.poses, evidence: evidence.as_deref(), cfg: &cfg, fps: scene.fps, up: up.as_ref(), cameras: &scene.cameras };
    let residuals = posefuse::output::export::write_all(&mut outputs, &a.out_dir, a.out.as_deref(), a.export, &what)?;
    for (person, r) in residuals {
        log::info!(
            "person_{person}.bvh: joints {:.1} mm (median), {:.1} mm (max) from poses.json: its bones are held at their median lengths",
            r.median_m * 1000.0,
            r.max_m * 1000.0
        );
    }
    let mut pictures = 0;
    if let Some(dir) = &a.overlay {
        pictures = posefuse::output::overlay::write(&mut outputs, dir, &scene, &rec.poses, a.overlay_every, images.as_ref())?;
    }
    let mut written = outputs.commit()?;
    if let Some(dir) = &a.overlay {
        // The pictures, staged last, are listed as their folder.
        written.truncate(written.len() - pictures);
        log::info!("{pictures} overlay pictures in {}", dir.display());
        written.push(dir.clone());
    }
    let mut summary = Summary::new(&scene, &rec, written);
    summary.up = up;
    Ok(summary)
}

/// Runs of frames as `a..b, c` (at most eight runs, then how many more).
fn frame_runs(runs: &[(usize, usize)]) -> String {
    let shown: Vec<String> = runs.iter().take(8).map(|&(a, b)| if a == b { a.to_string() } else { format!("{a}..{b}") }).collect();
    let more = runs.len().saturating_sub(8);
    if more > 0 { format!("{} and {more} more runs", shown.join(", ")) } else { shown.join(", ") }
}

fn print_table(s: &Summary) {
    println!("posefuse reconstruct: {}", s.scene);
    println!("  people {}   frames {}   cameras {}   backend {}", s.people, s.frames, s.cameras, s.backend);
    if let (Some(pcp), Some(mpjpe)) = (&s.pcp, s.mpjpe_m) {
        println!("  PCP mean-endpoint {:6.2} %   strict {:6.2} %   (actors averaged)   MPJPE {:.1} mm", pcp.mean_endpoint, pcp.strict, mpjpe * 1000.0);
    }
    let ids: Vec<String> = s.identities.iter().map(|i| format!("{} ({} frames, {}..{})", i.id, i.frames, i.first_frame, i.last_frame)).collect();
    println!("  identities: {}", ids.join(", "));
    let t = &s.tracking;
    if !t.ghosts.is_empty() || t.duplicate_poses > 0 {
        let ghosts: Vec<String> = t.ghosts.iter().map(|g| format!("{}..{} ({} frames, {})", g.first_frame, g.last_frame, g.frames, g.reason)).collect();
        let kept = if t.ghosts.iter().any(|g| g.id.is_some()) { "kept" } else { "left out; --keep-ghosts keeps them" };
        println!("  ghosts {} ({kept}): {}   duplicate poses merged {}", t.ghosts.len(), if ghosts.is_empty() { "none".into() } else { ghosts.join(", ") }, t.duplicate_poses);
    }
    if let Some(e) = &s.identity {
        for line in posefuse::eval::identity::lines(e) {
            println!("  {line}");
        }
    }
    let total: f64 = s.timings_s.iter().map(|t| t.1).sum();
    let stages: Vec<String> = s.timings_s.iter().map(|(n, t)| format!("{n} {t:.3}")).collect();
    println!("  seconds: {}   total {total:.3}", stages.join("   "));
    if let Some(up) = &s.up {
        println!("  up: {up}");
    }
    let names: Vec<String> = s.written.iter().map(|p| p.display().to_string()).collect();
    println!("  written: {}", names.join(", "));
    for m in &s.motion {
        let bones: Vec<String> = m.bones.iter().map(|b| format!("{} {:.0}+-{:.0}", b.name, b.median_mm, b.std_mm)).collect();
        let worst = m.bones.iter().map(|b| b.max_over_median).fold(0.0, f64::max);
        println!("  person {} ({} frames): bones (median+-std mm) {}", m.person, m.frames, bones.join(", "));
        println!("    jitter {:.2} mm (median |second difference|), longest bone {:.2}x its median", m.jitter_mm, worst);
        let outside: Vec<String> = m.bones.iter().filter(|b| !b.outside_frames.is_empty()).map(|b| format!("{} in frames {}", b.name, frame_runs(&b.outside_frames))).collect();
        if !outside.is_empty() {
            let r = posefuse::eval::motion::USUAL_RANGE;
            println!("    bones outside 1/{r}-{r}x their median: {}", outside.join("; "));
        }
    }
    let reproj = &s.reprojection;
    let cams: Vec<String> = reproj.per_camera_median_px.iter().map(|e| format!("{e:.1}")).collect();
    println!(
        "  reprojection error (limb joints, detections with score >= {}): median {:.1} px (per camera {}), mean {:.1} px",
        posefuse::evidence::MIN_EVIDENCE_SCORE,
        reproj.median_px,
        cams.join(" / "),
        reproj.mean_px
    );
}
