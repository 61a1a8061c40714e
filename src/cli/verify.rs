//! `posefuse verify`: both engines on the user's input, compared stage by stage against the
//! CPU/GPU contract (`posefuse::modes::verify`); the exit status says whether it holds.

use super::{InputArgs, MethodArgs};
use anyhow::Result;
use clap::Args;
use posefuse::bp::cpu::CpuEngine;
use posefuse::bp::gpu::GpuEngine;
use posefuse::modes::verify::Tolerances;

#[derive(Args)]
pub struct VerifyArgs {
    #[command(flatten)]
    input: InputArgs,
    #[command(flatten)]
    method: MethodArgs,
    /// Print the agreement as one JSON object.
    #[arg(long)]
    json: bool,
}

/// Whether the contract held.
pub fn run(a: VerifyArgs) -> Result<bool> {
    let scene = a.input.open()?;
    let cfg = a.method.config(scene.fps);
    cfg.check()?;
    let mut gpu = GpuEngine::new()?;
    let tol = Tolerances::default();
    let agreement = posefuse::modes::verify::verify(&scene, &cfg, &mut CpuEngine::new(), &mut gpu, &tol)?;
    let failures = agreement.failures(&tol);
    if a.json {
        let v = serde_json::json!({"scene": scene.name, "gpu": posefuse::bp::Engine::backend(&gpu), "agreement": agreement, "tolerances": tol, "failures": failures, "passed": failures.is_empty()});
        println!("{v}");
        return Ok(failures.is_empty());
    }
    let a = &agreement;
    println!("posefuse verify: {} ({} frames, {} window{}), CPU engine against {}", scene.name, scene.frames, a.windows, if a.windows == 1 { "" } else { "s" }, posefuse::bp::Engine::backend(&gpu));
    let share = |n: usize| 100.0 * n as f64 / a.variables.max(1) as f64;
    println!("  data term: largest difference {:.2e} (log), bound {:.0e}", a.data_term, tol.data_term);
    println!("  beliefs:   largest difference {:.2e} (probability), bound {:.0e}", a.belief, tol.belief);
    println!(
        "  argmax:    {} of {} variables chose the same hypothesis ({:.3} %); {} near ties (best two within {:.0e}), {} of them chosen differently; {} differ outside near ties",
        a.identical,
        a.variables,
        share(a.identical),
        a.near_ties,
        2.0 * tol.belief,
        a.near_ties_differing,
        a.differing
    );
    println!("  estimate:  positions within {:.2e} m (bound {:.0e}), confidences within {:.2e} (bound {:.0e}), where the choices agree", a.position_m, tol.position_m, a.confidence, tol.confidence);
    if failures.is_empty() {
        println!("  the GPU engine agrees with the CPU reference within the contract");
    } else {
        for f in &failures {
            println!("  FAILED {f}");
        }
    }
    Ok(failures.is_empty())
}
