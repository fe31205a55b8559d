//! Joints a recording holds but the gap workflow cannot analyse, found before calibration.
//!
//! The workflow explains a joint's readings as its commands passed through a lag, a dead time
//! and the catalogue's effects. That needs a joint whose command moves and whose readings follow
//! it. Real logs hold joints that do neither: a joint commanded to hold still (its lag and dead
//! time cannot be told from its data), a joint with its stiffness off or a sensor that no longer
//! reads (the readings stay put or drift with gravity), a joint logged with the opposite sign
//! convention. Analysed like the others, such a joint gets fitted a lag and play at the bounds
//! of their ranges, and its own dead time pulls the robot-wide one, which every other joint is
//! judged against. So each is left out of the analysis, with the reason in the report.
//!
//! The test is the correlation of readings with commands over all of the joint's samples. A
//! joint that follows its commands correlates far above the threshold of 0.5, with any effect of
//! the catalogue at the sizes a servo has: over the 520 data sets of the benchmark rows the
//! README gives, the least is 0.875 (an ankle with a one-sided speed limit of about 1 rad/s). One
//! that does not follow is near 0, and one with its sign flipped near −1.

use crate::joints::Joint;
use crate::motor::data::Recording;
use std::collections::BTreeMap;

/// A command that spans less than this (rad) does not move: two steps of the NAO's 12-bit
/// encoder (0.18°). A lag cannot be calibrated on a motion the sensor barely resolves.
pub const STILL_RAD: f64 = 2.0 * std::f64::consts::TAU / 4096.0;

/// Readings that correlate with their commands less than this do not follow them.
pub const FOLLOW_CORRELATION: f64 = 0.5;

/// Why a joint was left out.
#[derive(Clone, Debug, PartialEq)]
pub struct LeftOut {
    /// The joint.
    pub joint: Joint,
    /// One line for the report.
    pub reason: String,
}

/// How one joint's readings go with its commands, over all of its samples.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Following {
    /// The joint.
    pub joint: Joint,
    /// Samples.
    pub n: usize,
    /// Span of the commands (max − min), rad.
    pub command_span: f64,
    /// Span of the readings, rad.
    pub reading_span: f64,
    /// Correlation of readings with commands (0 when the readings never change).
    pub correlation: f64,
}

/// [`Following`] of each joint of `rec`, in joint order.
pub fn following(rec: &Recording) -> Vec<Following> {
    // per joint: sample count, sums and ranges, pooled over the trials
    #[derive(Default)]
    struct Acc {
        n: usize,
        sc: f64,
        sm: f64,
        scc: f64,
        smm: f64,
        scm: f64,
        c: (f64, f64),
        m: (f64, f64),
    }
    let mut acc: BTreeMap<Joint, Acc> = BTreeMap::new();
    for tr in &rec.trials {
        for (j, s) in &tr.joints {
            let a = acc.entry(*j).or_insert_with(|| Acc {
                c: (f64::INFINITY, f64::NEG_INFINITY),
                m: (f64::INFINITY, f64::NEG_INFINITY),
                ..Acc::default()
            });
            for (&c, &m) in s.command.iter().zip(&s.measured) {
                a.n += 1;
                a.sc += c;
                a.sm += m;
                a.c = (a.c.0.min(c), a.c.1.max(c));
                a.m = (a.m.0.min(m), a.m.1.max(m));
            }
        }
    }
    // second pass about the means, so that a joint held far from zero loses no precision
    for a in acc.values_mut() {
        let n = a.n.max(1) as f64;
        (a.sc, a.sm) = (a.sc / n, a.sm / n);
    }
    for tr in &rec.trials {
        for (j, s) in &tr.joints {
            let a = acc.get_mut(j).expect("accumulated above");
            for (&c, &m) in s.command.iter().zip(&s.measured) {
                let (dc, dm) = (c - a.sc, m - a.sm);
                a.scc += dc * dc;
                a.smm += dm * dm;
                a.scm += dc * dm;
            }
        }
    }
    acc.into_iter()
        .filter(|(_, a)| a.n > 0)
        .map(|(joint, a)| Following {
            joint,
            n: a.n,
            command_span: a.c.1 - a.c.0,
            reading_span: a.m.1 - a.m.0,
            correlation: if a.scc > 0.0 && a.smm > 0.0 {
                a.scm / (a.scc * a.smm).sqrt()
            } else {
                0.0
            },
        })
        .collect()
}

/// The joints of `rec` the workflow cannot analyse, in joint order.
pub fn screen(rec: &Recording) -> Vec<LeftOut> {
    following(rec)
        .into_iter()
        .filter_map(|f| {
            let rho = f.correlation;
            let reason = if f.command_span < STILL_RAD {
                format!(
                    "its command never moves (it spans {:.2}°), so its lag and dead time cannot \
                     be calibrated",
                    f.command_span.to_degrees()
                )
            } else if rho >= FOLLOW_CORRELATION {
                return None;
            } else if rho <= -FOLLOW_CORRELATION {
                format!(
                    "its readings move against its commands (correlation {rho:.2} over {} \
                     samples): logged with the opposite sign convention?",
                    f.n
                )
            } else {
                format!(
                    "its readings do not follow its commands: they span {:.2}° while the \
                     commands span {:.2}° (correlation {rho:.2} over {} samples); a joint without \
                     stiffness, or a sensor that does not read?",
                    f.reading_span.to_degrees(),
                    f.command_span.to_degrees(),
                    f.n
                )
            };
            Some(LeftOut {
                joint: f.joint,
                reason,
            })
        })
        .collect()
}

/// `rec` with the joints `out` moved from its recorded joints to its held ones: the analysis
/// does not see them, and a replay still commands them as the recording did (its commands are
/// the best guess at the posture the robot held).
pub fn without(rec: &Recording, out: &[LeftOut]) -> Recording {
    let mut r = rec.clone();
    for tr in &mut r.trials {
        for l in out {
            if let Some(s) = tr.joints.remove(&l.joint) {
                tr.held.insert(l.joint, s.command);
            }
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motor::data::{Series, Trial};

    /// Two trials of `joints`, each reading `f(command)`, on steps between 0 and 0.3 rad.
    fn rec(joints: &[(Joint, fn(f64, usize) -> f64)]) -> Recording {
        let trials = (0..2u64)
            .map(|id| {
                let n = 200;
                let command: Vec<f64> = (0..n)
                    .map(|i| {
                        if (i / 40) % 2 == 0 {
                            0.1
                        } else {
                            0.3 + 0.05 * id as f64
                        }
                    })
                    .collect();
                Trial {
                    id,
                    time: (0..n).map(|i| i as f64 * 0.01).collect(),
                    joints: joints
                        .iter()
                        .map(|&(j, f)| {
                            let measured =
                                command.iter().enumerate().map(|(i, &c)| f(c, i)).collect();
                            (
                                j,
                                Series {
                                    command: command.clone(),
                                    measured,
                                },
                            )
                        })
                        .collect(),
                    ..Default::default()
                }
            })
            .collect();
        Recording { trials }
    }

    #[test]
    fn no_joint_of_the_independent_benchmarks_data_sets_is_left_out() {
        // seed 1's 40 data sets under both excitations, every catalogue effect among them; the
        // least correlation is that of a joint with dry friction or a slow side (README)
        use crate::gap::bench::independent_case_at;
        use crate::gap::independent::record_independent;
        use crate::gap::synth::Excitation;
        for ex in [Excitation::Steps, Excitation::Doublets] {
            for (ef, n) in [(false, 30), (true, 10)] {
                for i in 0..n {
                    let mut c = independent_case_at(i, ef, 1);
                    c.excitation = ex;
                    let out = screen(&record_independent(&c));
                    assert!(out.is_empty(), "{ex:?} set {i} (effect-free {ef}): {out:?}");
                }
            }
        }
    }

    #[test]
    fn joints_that_follow_their_commands_are_kept_even_with_a_gain_an_offset_and_a_lag() {
        // the reading three ticks late, 10 % short and 2° off: every effect at a servo's size
        let r = rec(&[
            (Joint::LKneePitch, |c, _| c),
            (Joint::RKneePitch, |c, i| {
                0.9 * if i % 40 < 3 { 0.2 } else { c } + 0.035
            }),
        ]);
        assert_eq!(screen(&r), vec![]);
    }

    #[test]
    fn a_stuck_joint_a_flipped_one_and_a_still_command_are_left_out_with_their_reasons() {
        let mut r = rec(&[
            (Joint::LHipPitch, |c, _| c),
            (Joint::LKneePitch, |_, i| 0.8 + 1e-4 * (i % 3) as f64),
            (Joint::LAnklePitch, |c, _| -c),
        ]);
        // RHipRoll commanded to hold still; its readings move
        for tr in &mut r.trials {
            let n = tr.time.len();
            tr.joints.insert(
                Joint::RHipRoll,
                Series {
                    command: vec![0.05; n],
                    measured: (0..n)
                        .map(|i| 0.05 + 0.01 * (i as f64 * 0.1).sin())
                        .collect(),
                },
            );
        }
        let out = screen(&r);
        let names: Vec<&str> = out.iter().map(|l| l.joint.name()).collect();
        assert_eq!(names, ["LKneePitch", "LAnklePitch", "RHipRoll"], "{out:?}");
        assert!(out[0].reason.contains("do not follow"), "{}", out[0].reason);
        assert!(
            out[1].reason.contains("sign convention"),
            "{}",
            out[1].reason
        );
        assert!(out[2].reason.contains("never moves"), "{}", out[2].reason);
        let kept = without(&r, &out);
        for (t, t0) in kept.trials.iter().zip(&r.trials) {
            assert_eq!(
                t.joints.keys().copied().collect::<Vec<_>>(),
                [Joint::LHipPitch]
            );
            // the left-out joints are still commanded in a replay, as recorded
            assert_eq!(t.held.len(), 3);
            assert_eq!(
                t.held[&Joint::LKneePitch],
                t0.joints[&Joint::LKneePitch].command
            );
        }
    }
}
