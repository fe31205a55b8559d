//! The recorded-data format shared by the simulator, the motor tools and the gap workflow:
//! a CSV with header `trial,time_s,joint,command_rad,measured_rad`, one row per joint per 10 ms
//! tick, `time_s` restarting at 0 in every trial. Real robot logs in this format work the same.

use crate::error::{Result, SimError};
use crate::io::{data_error, CsvData};
use crate::joints::Joint;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// One joint's series in a trial.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    /// Command sent at each tick, rad.
    pub command: Vec<f64>,
    /// Reading at each tick, rad.
    pub measured: Vec<f64>,
}

/// One trial: a time grid and the series of the joints recorded in it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trial {
    /// Trial id as written in the file.
    pub id: u64,
    /// Tick times, s, from 0.
    pub time: Vec<f64>,
    /// Recorded joints.
    pub joints: BTreeMap<Joint, Series>,
    /// Commands of joints that a replay plays but no analysis reads (the gap workflow's
    /// screen moves a joint here when it cannot analyse it, so that the replayed robot still
    /// holds the posture it was commanded). Empty in a parsed file.
    pub held: BTreeMap<Joint, Vec<f64>>,
}

/// A whole recording.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Recording {
    /// Trials in file order.
    pub trials: Vec<Trial>,
}

impl Recording {
    /// Parses the CSV text; errors name the file, line and column.
    pub fn parse(text: &str, file: &str) -> Result<Recording> {
        let mut csv = CsvData::new(text, file)?;
        let col = |name: &str| csv.require(name, "trial,time_s,joint,command_rad,measured_rad");
        let (ct, cs, cj, cc, cm) = (
            col("trial")?,
            col("time_s")?,
            col("joint")?,
            col("command_rad")?,
            col("measured_rad")?,
        );
        let mut trials: Vec<Trial> = Vec::new();
        let mut index: BTreeMap<u64, usize> = BTreeMap::new();
        // per (trial, joint): the times seen, to check monotonic time
        let mut times: BTreeMap<(u64, Joint), Vec<f64>> = BTreeMap::new();
        for rec in csv.rows() {
            let rec = rec?;
            let num = |c: usize, name: &str| rec.number(c, name);
            let trial = rec.trial(ct)?;
            let t = num(cs, "time_s")?;
            let name = rec.field(cj, "joint")?;
            let joint = Joint::from_name(name)
                .ok_or_else(|| rec.error(format!("column `joint`: unknown joint `{name}`")))?;
            let (c, m) = (num(cc, "command_rad")?, num(cm, "measured_rad")?);
            for (v, col) in [(c, "command_rad"), (m, "measured_rad")] {
                // no NAO joint turns further than ±2.09 rad; beyond half a turn is not an angle
                // of this robot (degrees written as radians, a wrapped or garbled value)
                if v.abs() > std::f64::consts::PI {
                    return Err(rec.error(format!(
                        "column `{col}`: {v} rad is beyond ±π, outside every NAO joint's range \
                         (degrees written as radians?)"
                    )));
                }
            }
            let ts = times.entry((trial, joint)).or_default();
            if let Some(prev) = ts.last() {
                if t <= *prev {
                    return Err(rec.error(format!("column `time_s`: {t} does not increase for {name} in trial {trial} (previous {prev})")));
                }
            }
            ts.push(t);
            let ti = *index.entry(trial).or_insert_with(|| {
                trials.push(Trial {
                    id: trial,
                    ..Default::default()
                });
                trials.len() - 1
            });
            let tr = &mut trials[ti];
            let s = tr.joints.entry(joint).or_default();
            s.command.push(c);
            s.measured.push(m);
            if s.command.len() > tr.time.len() {
                tr.time.push(t);
            } else if (tr.time[s.command.len() - 1] - t).abs() > 1e-6 {
                return Err(rec.error(format!(
                    "column `time_s`: {t} is off the trial's time grid ({} expected)",
                    tr.time[s.command.len() - 1]
                )));
            }
        }
        for tr in &trials {
            for (j, s) in &tr.joints {
                if s.command.len() != tr.time.len() {
                    return Err(data_error(
                        file,
                        0,
                        format!(
                            "trial {}: {} has {} samples, the trial has {}",
                            tr.id,
                            j.name(),
                            s.command.len(),
                            tr.time.len()
                        ),
                    ));
                }
            }
        }
        if trials.is_empty() {
            return Err(data_error(file, 2, "no data rows".into()));
        }
        Ok(Recording { trials })
    }

    /// Reads a recording file.
    pub fn read(path: &Path) -> Result<Recording> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.into(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// The recording as a reader of its CSV sees it: written with [`Self::to_csv`] and parsed
    /// back, so an analysis of it equals one of the written file (the CSV rounds the values).
    pub fn as_written(&self) -> Result<Recording> {
        Recording::parse(&self.to_csv(), "recorded data (as written to CSV)")
    }

    /// The CSV text.
    pub fn to_csv(&self) -> String {
        let mut s = String::from("trial,time_s,joint,command_rad,measured_rad\n");
        for tr in &self.trials {
            for (k, t) in tr.time.iter().enumerate() {
                for (j, series) in &tr.joints {
                    let _ = writeln!(
                        s,
                        "{},{:.3},{},{:.9},{:.9}",
                        tr.id,
                        t,
                        j.name(),
                        series.command[k],
                        series.measured[k]
                    );
                }
            }
        }
        s
    }

    /// Every joint that appears.
    pub fn joints(&self) -> Vec<Joint> {
        let mut v: Vec<Joint> = self
            .trials
            .iter()
            .flat_map(|t| t.joints.keys().copied())
            .collect();
        v.sort();
        v.dedup();
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "trial,time_s,joint,command_rad,measured_rad\n0,0.00,LKneePitch,0.1,0.1\n0,0.01,LKneePitch,0.2,0.1\n1,0.00,LKneePitch,0.1,0.1\n";

    #[test]
    fn round_trips_through_csv() {
        let r = Recording::parse(GOOD, "g.csv").unwrap();
        assert_eq!(r.trials.len(), 2);
        let again = Recording::parse(&r.to_csv(), "again").unwrap();
        assert_eq!(r, again);
    }

    #[test]
    fn errors_name_line_and_column() {
        let cases = [
            (
                GOOD.replace("measured_rad", "meas"),
                "line 1",
                "measured_rad",
            ),
            (
                GOOD.replace("0,0.01,LKneePitch", "0,0.01,LKnee"),
                "line 3",
                "unknown joint",
            ),
            (
                GOOD.replace("0,0.01,LKneePitch,0.2", "0,0.00,LKneePitch,0.2"),
                "line 3",
                "does not increase",
            ),
            (GOOD.replace("0.2,0.1", "NaN,0.1"), "line 3", "command_rad"),
            // 11.5° written as radians: beyond half a turn, no NAO joint's angle
            (
                GOOD.replace("0.2,0.1", "0.2,11.5"),
                "line 3",
                "measured_rad",
            ),
            (GOOD.replace("0.2,0.1", "-1e300,0.1"), "line 3", "beyond ±π"),
        ];
        for (text, line, what) in cases {
            let e = Recording::parse(&text, "x.csv").unwrap_err().to_string();
            assert!(
                e.contains("x.csv") && e.contains(line) && e.contains(what),
                "{e}"
            );
        }
    }
}
