use nao_kick_sim::gap::{bench, joints::analyse, model::ModelFile, synth, GapOptions};
use nao_kick_sim::WorldConfig;
fn main() {
    let base = WorldConfig::embedded();
    let idx: usize = std::env::args().nth(1).unwrap().parse().unwrap();
    let free = std::env::args().nth(2).is_some();
    let c = bench::case(&base, idx, free, 1);
    let rec = synth::record(&c).unwrap();
    let a = analyse(&rec, &ModelFile::default_model(), &GapOptions::default()).unwrap();
    println!("hidden {:?}", c.hidden);
    for j in &a.joints {
        println!(
            "{:12} cal {:.3} fin {:.3} | {}",
            j.joint.name(),
            j.calibrated.heldout_rmse,
            j.final_.heldout_rmse,
            j.candidates
                .iter()
                .map(|c| format!(
                    "r{} {} {:.2}/{:.0}{} {:?}",
                    c.round,
                    c.effect.name(),
                    c.heldout_ratio,
                    c.delta_bic,
                    if c.passed { "✓" } else { "" },
                    c.params
                        .iter()
                        .map(|p| (p.1 * 1e4).round() / 1e4)
                        .collect::<Vec<_>>()
                ))
                .collect::<Vec<_>>()
                .join("; ")
        );
    }
}
