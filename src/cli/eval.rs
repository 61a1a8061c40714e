//! `posefuse eval`: reconstruct an evaluation dataset and score it the way the paper does.

use super::{MethodArgs, parse_range, reconstruct_shown};
use anyhow::Result;
use clap::Args;
use posefuse::bp::Backend;
use posefuse::crf::Factors;
use std::path::PathBuf;

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Dataset {
    Shelf,
    Campus,
}

#[derive(Args)]
pub struct EvalArgs {
    dataset: Dataset,
    /// The dataset folder (e.g. ../shared/datasets/shelf).
    #[arg(long)]
    data: PathBuf,
    /// A calibration file to use instead of the dataset's own, in any supported format
    /// (VoxelPose .json, Calib.toml, .qca.txt, intri.yml / extri.yml).
    #[arg(long)]
    calib: Option<PathBuf>,
    /// Ground truth to score against (default: the dataset's).
    #[arg(long)]
    gt: Option<PathBuf>,
    /// Score only frames A..B (inclusive); default: every frame the ground truth covers.
    /// Reconstruction always runs over every frame of the detections.
    #[arg(long, value_parser = parse_range)]
    frames: Option<(usize, usize)>,
    /// Campus only: simulate the 2D evidence with the synthetic detector model on Campus's
    /// real rig and ground truth (required: no real Campus detections are available).
    #[arg(long)]
    simulate: bool,
    /// Seed of the simulated evidence.
    #[arg(long, default_value_t = 1)]
    simulate_seed: u64,
    /// Also run the paper's Table II: data only, temporal + data, collision + data, all.
    #[arg(long)]
    ablation: bool,
    /// Write the poses here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write a bar chart of mean-endpoint PCP per part and actor (PNG) to this file.
    #[arg(long)]
    plot: Option<PathBuf>,
    #[arg(long)]
    json: bool,
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    backend: Backend,
    #[command(flatten)]
    method: MethodArgs,
}

fn eval_json(e: &posefuse::eval::Evaluation) -> serde_json::Value {
    let per = |strict: bool| {
        let actors: serde_json::Map<String, serde_json::Value> = e
            .actors
            .iter()
            .map(|a| {
                let p = if strict { &a.strict } else { &a.mean_endpoint };
                (format!("{}", a.id + 1), serde_json::to_value(p).unwrap())
            })
            .collect();
        let (avg, w) = if strict { (e.strict_average, e.strict_weighted) } else { (e.mean_endpoint_average, e.mean_endpoint_weighted) };
        serde_json::json!({"average": avg, "weighted_average": w, "actors": actors})
    };
    serde_json::json!({"mean_endpoint": per(false), "strict": per(true), "mpjpe_m": e.mpjpe_m, "frames": e.frames})
}

pub fn run(a: EvalArgs) -> Result<()> {
    // No output may be one of the files read (checked before the run).
    let mut inputs = posefuse::input::Input::Folder(a.data.clone()).paths();
    inputs.files.extend(a.calib.iter().chain(&a.gt).cloned());
    let outputs = posefuse::output::outputs::Outputs::new(&inputs);
    for p in a.out.iter().chain(&a.plot) {
        outputs.check(p, false)?;
    }
    let scene = match a.dataset {
        Dataset::Shelf => posefuse::input::datasets::shelf(&a.data, a.calib.as_deref(), a.gt.as_deref())?,
        Dataset::Campus if !a.simulate => anyhow::bail!(
            "no real 2D detections are available for Campus; --simulate runs its real rig and ground truth with simulated evidence"
        ),
        Dataset::Campus => posefuse::input::datasets::campus_simulated(&a.data, a.calib.as_deref(), a.gt.as_deref(), a.simulate_seed)?,
    };
    let dataset = if a.dataset == Dataset::Shelf { "shelf" } else { "campus" };
    let simulated = a.dataset == Dataset::Campus;
    // The paper's convention (detected head joints raised 10 cm) is for real detections only.
    let paper_dz = (!simulated).then_some(0.10);
    let gt = scene.gt.clone().ok_or_else(|| anyhow::anyhow!("{}: no ground truth found (use --gt FILE)", a.data.display()))?;
    let (g0, g1) = (gt.frames.iter().map(|f| f.frame).min().unwrap_or(0), gt.frames.iter().map(|f| f.frame).max().unwrap_or(0));
    let range = a.frames.unwrap_or((g0, g1));
    let (s0, s1) = (scene.first_frame, scene.first_frame + scene.frames - 1);
    if range.0 > range.1 || range.0 < s0.max(g0) || range.1 > s1.min(g1) {
        anyhow::bail!("--frames {}..{} is outside the data: detections cover {s0}..{s1}, the ground truth {g0}..{g1}", range.0, range.1);
    }
    let cfg = a.method.config(scene.fps);
    cfg.check()?;
    let mut engine = posefuse::bp::open_engine(a.backend)?;
    let rec = reconstruct_shown(&scene, &cfg, engine.as_mut(), a.json, "factors all")?;
    if let Some(out) = &a.out {
        posefuse::output::poses_json::write(out, &rec.poses, &cfg)?;
    }
    let s = posefuse::eval::score(&gt, &rec.poses, range, paper_dz);
    if let Some(plot) = &a.plot {
        let evidence = if simulated { " (simulated evidence)" } else { "" };
        let title = format!("{dataset} {}-{}{evidence}: mean-endpoint PCP {:.2}", range.0, range.1, s.written.mean_endpoint_average);
        posefuse::eval::plot::write(plot, &s.written, &title)?;
    }
    let identity = posefuse::eval::identity::evaluate(&gt, &rec.poses, Some(range));
    let mut ablation = Vec::new();
    if a.ablation {
        for f in [Factors::Data, Factors::Temporal, Factors::Collision, Factors::Limb, Factors::All] {
            let mut c = cfg.clone();
            c.crf.factors = f;
            let r = if f == cfg.crf.factors { rec.clone() } else { reconstruct_shown(&scene, &c, engine.as_mut(), a.json, &format!("factors {f:?}"))? };
            ablation.push((f, posefuse::eval::score(&gt, &r.poses, range, paper_dz)));
        }
    }
    let e = Evaluated { dataset, simulated, range, scene_frames: (s0, s1), rec, s, identity, ablation };
    if a.json { print_json(&e, a.ablation) } else { print_text(&e, a.ablation) }
    Ok(())
}

/// What `eval` found, for printing.
struct Evaluated {
    dataset: &'static str,
    simulated: bool,
    /// The frames scored, and those reconstructed.
    range: (usize, usize),
    scene_frames: (usize, usize),
    rec: posefuse::Reconstruction,
    s: posefuse::eval::Scored,
    identity: posefuse::eval::identity::IdentityEvaluation,
    ablation: Vec<(Factors, posefuse::eval::Scored)>,
}

fn print_json(e: &Evaluated, with_ablation: bool) {
    let Evaluated { dataset, simulated, range, rec, s, identity, ablation, .. } = e;
    let simulated = *simulated;
    let timings: serde_json::Map<String, serde_json::Value> = rec.timings.iter().map(|(n, s)| (n.to_string(), (*s).into())).collect();
    let mut v = serde_json::json!({
        "dataset": dataset,
        "evidence": if simulated { "SIMULATED by the synthetic detector model: not comparable with published numbers" } else { "real OpenPose BODY_25 detections" },
        "frames_evaluated": [range.0, range.1],
        "frames": s.written.frames,
        "people": rec.people,
        "backend": rec.backend,
        "head_convention": "the head rule (docs/DESIGN.md): bottom and top head 10 cm above the detected neck and head centre along the torso, 4 cm forward",
        "pcp": eval_json(&s.written)["mean_endpoint"].clone(),
        "mpjpe_m": s.written.mpjpe_m,
        "learned_head_offset": {"offsets_m": {"bottom_head": s.learned_offsets[0], "top_head": s.learned_offsets[1]}, "scores": eval_json(&s.learned)},
        "paper_convention": s.paper.as_ref().map(eval_json),
        "identity": identity,
        "tracking": rec.tracking,
        "timings_s": timings,
    });
    v["pcp"] = serde_json::json!({"mean_endpoint": eval_json(&s.written)["mean_endpoint"], "strict": eval_json(&s.written)["strict"]});
    if with_ablation {
        v["ablation"] = ablation.iter().map(|(f, sc)| (format!("{f:?}").to_lowercase(), eval_json(&sc.written))).collect::<serde_json::Map<_, _>>().into();
    }
    println!("{v}");
}

fn print_text(e: &Evaluated, with_ablation: bool) {
    let Evaluated { dataset, simulated, range, scene_frames: (s0, s1), rec, s, identity, ablation } = e;
    let simulated = *simulated;
    if simulated {
        println!("NOTE: the 2D evidence is SIMULATED (synthetic detector model on Campus's real cameras and ground truth); these numbers are not comparable with published Campus results.");
    }
    println!("posefuse eval {dataset}: frames {}..{} scored ({} frames; reconstruction over {s0}..{s1}), {} people found, backend {}", range.0, range.1, s.written.frames, rec.people, rec.backend);
    println!("PCP, mean-endpoint (as mvpose and VoxelPose compute it); head joints by the head rule (docs/DESIGN.md):");
    print!("{}", posefuse::eval::table(&s.written, false));
    println!("PCP, strict (both endpoints within half the limb length); same convention:");
    print!("{}", posefuse::eval::table(&s.written, true));
    println!(
        "With a head/neck offset learned two-fold on disjoint halves of the scored frames (bottom head {:+.3?} m, top head {:+.3?} m): mean-endpoint {:.2}, strict {:.2}",
        s.learned_offsets[0], s.learned_offsets[1], s.learned.mean_endpoint_average, s.learned.strict_average
    );
    if let Some(p) = &s.paper {
        println!("With the paper's convention (the detected neck and head centre raised 10 cm): mean-endpoint {:.2}, strict {:.2}", p.mean_endpoint_average, p.strict_average);
    }
    println!("MPJPE {:.1} mm   paper, Table I average: Shelf 88.92, Campus 85.15", s.written.mpjpe_m * 1000.0);
    println!("Identities (poses matched to actors one to one under {} m mean joint distance):", posefuse::eval::identity::MATCH_M);
    for line in posefuse::eval::identity::lines(&identity) {
        println!("  {line}");
    }
    if !rec.tracking.ghosts.is_empty() {
        println!("  tracking left out {} ghosts (--keep-ghosts keeps them)", rec.tracking.ghosts.len());
    }
    let stages: Vec<String> = rec.timings.iter().map(|(n, t)| format!("{n} {t:.2}")).collect();
    println!("seconds: {}", stages.join("   "));
    if with_ablation {
        println!("Table II (mean-endpoint PCP, all parts):");
        println!("  {:<8}{:>9}{:>14}{:>14}{:>15}{:>9}", "", "Data", "Temp + Data", "Col + Data", "Limb + Data", "All");
        let ids: Vec<usize> = ablation[0].1.written.actors.iter().map(|x| x.id).collect();
        for (i, id) in ids.iter().enumerate() {
            let v: Vec<f64> = ablation.iter().map(|(_, sc)| sc.written.actors[i].mean_endpoint.all).collect();
            println!("  Actor{:<3}{:>9.2}{:>14.2}{:>14.2}{:>15.2}{:>9.2}", id + 1, v[0], v[1], v[2], v[3], v[4]);
        }
        let v: Vec<f64> = ablation.iter().map(|(_, sc)| sc.written.mean_endpoint_average).collect();
        println!("  {:<8}{:>9.2}{:>14.2}{:>14.2}{:>15.2}{:>9.2}", "Average", v[0], v[1], v[2], v[3], v[4]);
    }
}
