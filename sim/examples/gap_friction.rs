use nao_kick_sim::gap::fit::{fit, sse, Effect, FitSpec, Segment};
use nao_kick_sim::gap::model::ModelFile;
use nao_kick_sim::gap::synth::{apply, record, Case, HiddenEffect, Style};
use nao_kick_sim::motor::model::Discretisation;
use nao_kick_sim::{Joint, WorldConfig};
fn main() {
    let base = WorldConfig::embedded();
    let args: Vec<String> = std::env::args().collect();
    let eff = Effect::from_name(&args[1]).unwrap();
    let val: f64 = args[2].parse().unwrap();
    let j = Joint::from_name(args.get(3).map(String::as_str).unwrap_or("LKneePitch")).unwrap();
    let mut w = base.clone();
    let key = match eff {
        Effect::Backlash => "width_rad",
        Effect::CoulombFriction => "threshold_rad",
        _ => panic!(),
    };
    apply(
        &mut w,
        &HiddenEffect {
            effect: eff,
            joint: j,
            params: vec![(key, val)],
        },
    );
    let case = Case {
        world: w,
        joints: vec![j],
        hidden: vec![],
        trials: 6,
        seconds: 3.0,
        seed: 5,
        style: Style::Steps,
    };
    let rec = record(&case).unwrap();
    let segs: Vec<Segment> = rec
        .trials
        .iter()
        .map(|t| {
            let s = &t.joints[&j];
            Segment {
                trial: t.id,
                command: s.command.clone(),
                measured: s.measured.clone(),
            }
        })
        .collect();
    // steady-state errors at the end of each hold
    let s = &segs[0];
    let mut errs = vec![];
    for k in 1..s.command.len() {
        if s.command[k] != s.command[k - 1] {
            errs.push((
                (s.measured[k - 1] - s.command[k - 1]).to_degrees(),
                (s.command[k] - s.command[k - 1]).to_degrees(),
            ));
        }
    }
    println!(
        "end-of-hold errors (deg) and next step: {:?}",
        errs.iter()
            .map(|(a, b)| format!("{a:+.2}/{b:+.1}"))
            .collect::<Vec<_>>()
    );
    let disc = Discretisation::default();
    let m0 = ModelFile::default_model().joint_model(j).unwrap();
    let (cal, s0) = fit(
        &m0,
        &disc,
        &segs,
        FitSpec {
            delay: false,
            effect: None,
        },
        1,
    );
    println!(
        "calibrated T {:.4} D {:.3} V {:.2} rmse {:.3}",
        cal.motor.t_s,
        cal.motor.d,
        cal.motor.v_max_rad_s,
        (s0 / sse(&cal, &disc, &segs).1 as f64).sqrt().to_degrees()
    );
    for e in [Effect::Backlash, Effect::CoulombFriction] {
        let (m, s1) = fit(
            &cal,
            &disc,
            &segs,
            FitSpec {
                delay: false,
                effect: Some(e),
            },
            2,
        );
        println!(
            "{:?}: {:?} T {:.4} D {:.3} rmse {:.3}",
            e,
            e.params_of(&m),
            m.motor.t_s,
            m.motor.d,
            (s1 / sse(&m, &disc, &segs).1 as f64).sqrt().to_degrees()
        );
    }
}
