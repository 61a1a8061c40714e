//! BP on `shared/bench`'s instances with that folder's factor graph (flooding, no damping)
//! agrees with the stored reference beliefs (PGMax, float32) to 1e-4.

mod common;

use posefuse::input::bench_instance;

#[test]
fn flooding_beliefs_match_the_reference_engine() {
    let Some(dir) = common::shared("bench") else { return };
    for t in [10, 30] {
        let inst = bench_instance::read(&dir.join(format!("instance_T{t}.npz"))).unwrap();
        let reference = bench_instance::read_reference(&dir.join(format!("reference_beliefs_pgmax_T{t}.npz")), &inst).unwrap();
        let run = posefuse::modes::bench::run_instance(&inst, posefuse::crf::Schedule::Flooding, &mut posefuse::bp::cpu::CpuEngine::new(), 1, Some(&reference)).unwrap();
        let diff = run.max_abs_belief_diff.unwrap();
        assert!(diff <= 1e-4, "T={t}: max |belief - reference| = {diff}");
        assert_eq!(run.argmax_agreement, Some(1.0), "T={t}");
        // The README's accuracy figures: BP 0.91-1.13 cm mean error.
        assert!(run.mean_error_m < 0.0125, "T={t}: mean error {} m", run.mean_error_m);
    }
}

/// The default schedule's chains on the same graph (`--instance-schedule parallel`): their own
/// fixed point, not flooding's, and as accurate (README: BP 0.91-1.13 cm; the data term alone
/// 5.8-6.7 cm).
#[test]
fn the_chains_solve_the_instances_as_well_as_flooding() {
    let Some(dir) = common::shared("bench") else { return };
    for t in [10, 30] {
        let inst = bench_instance::read(&dir.join(format!("instance_T{t}.npz"))).unwrap();
        let run = posefuse::modes::bench::run_instance(&inst, posefuse::crf::Schedule::Parallel, &mut posefuse::bp::cpu::CpuEngine::new(), 1, None).unwrap();
        assert!(run.mean_error_m < 0.0125, "T={t}: mean error {} m", run.mean_error_m);
    }
}

#[test]
fn a_corrupt_instance_is_a_clear_error() {
    let Some(dir) = common::shared("bench") else { return };
    let bytes = std::fs::read(dir.join("instance_T10.npz")).unwrap();
    let p = std::env::temp_dir().join(format!("posefuse-trunc-{}.npz", std::process::id()));
    std::fs::write(&p, &bytes[..bytes.len() / 3]).unwrap();
    let err = bench_instance::read(&p).err().unwrap().to_string();
    assert!(err.contains(&p.display().to_string()), "{err}");
    std::fs::remove_file(&p).unwrap();
}
