//! Reading demonstrations from CSV: columns `t,x,y,z`, optionally `vx,vy,vz,ax,ay,az`.

use super::dmp::Demonstration;
use crate::error::{Result, SimError};
use std::path::Path;

/// Parses a demonstration CSV; `file` names it in errors (which give the line).
pub fn parse_demo_csv(text: &str, file: &str) -> Result<Demonstration> {
    let err = |line: usize, reason: String| SimError::Data {
        file: file.into(),
        line,
        reason,
    };
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let header: Vec<String> = rdr
        .headers()
        .map_err(|e| err(1, e.to_string()))?
        .iter()
        .map(str::to_string)
        .collect();
    let col = |name: &str| header.iter().position(|h| h == name);
    let need = |name: &str| {
        col(name).ok_or_else(|| err(1, format!("missing column `{name}` (need t,x,y,z)")))
    };
    let (ct, cx, cy, cz) = (need("t")?, need("x")?, need("y")?, need("z")?);
    let vel = [col("vx"), col("vy"), col("vz")];
    let acc = [col("ax"), col("ay"), col("az")];
    let has_vel = vel.iter().all(Option::is_some);
    let has_acc = acc.iter().all(Option::is_some);
    if vel.iter().any(Option::is_some) && !has_vel {
        return Err(err(1, "velocity columns must be all of vx,vy,vz".into()));
    }
    if acc.iter().any(Option::is_some) && !has_acc {
        return Err(err(
            1,
            "acceleration columns must be all of ax,ay,az".into(),
        ));
    }
    let mut demo = Demonstration {
        yd: has_vel.then(Vec::new),
        ydd: has_acc.then(Vec::new),
        ..Default::default()
    };
    for (i, rec) in rdr.records().enumerate() {
        let line = i + 2;
        let rec = rec.map_err(|e| err(line, e.to_string()))?;
        let get = |c: usize, name: &str| -> Result<f64> {
            let s = rec
                .get(c)
                .ok_or_else(|| err(line, format!("column `{name}` is missing")))?;
            let v: f64 = s
                .parse()
                .map_err(|_| err(line, format!("column `{name}`: `{s}` is not a number")))?;
            if !v.is_finite() {
                return Err(err(line, format!("column `{name}` is {v}")));
            }
            Ok(v)
        };
        let t = get(ct, "t")?;
        if let Some(prev) = demo.t.last() {
            if t <= *prev {
                return Err(err(
                    line,
                    format!("time {t} does not increase (previous {prev})"),
                ));
            }
        }
        demo.t.push(t);
        demo.y
            .push(vec![get(cx, "x")?, get(cy, "y")?, get(cz, "z")?]);
        if let Some(v) = demo.yd.as_mut() {
            v.push(vec![
                get(vel[0].unwrap(), "vx")?,
                get(vel[1].unwrap(), "vy")?,
                get(vel[2].unwrap(), "vz")?,
            ]);
        }
        if let Some(a) = demo.ydd.as_mut() {
            a.push(vec![
                get(acc[0].unwrap(), "ax")?,
                get(acc[1].unwrap(), "ay")?,
                get(acc[2].unwrap(), "az")?,
            ]);
        }
    }
    if demo.t.len() < 4 {
        return Err(err(
            demo.t.len() + 1,
            format!("needs at least 4 samples, got {}", demo.t.len()),
        ));
    }
    Ok(demo)
}

/// Reads a demonstration CSV file.
pub fn read_demo_csv(path: &Path) -> Result<Demonstration> {
    let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
        path: path.into(),
        source,
    })?;
    parse_demo_csv(&text, &path.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_number_names_line_and_column() {
        let text = "t,x,y,z\n0,0,0,0\n0.01,1,0,0\n0.02,abc,0,0\n0.03,1,0,0\n";
        let e = parse_demo_csv(text, "d.csv").unwrap_err().to_string();
        assert!(
            e.contains("d.csv") && e.contains("line 4") && e.contains("`x`"),
            "{e}"
        );
    }

    #[test]
    fn too_few_samples_and_non_monotonic_time_are_rejected() {
        assert!(parse_demo_csv("t,x,y,z\n0,0,0,0\n0.01,1,0,0\n", "d").is_err());
        let e = parse_demo_csv(
            "t,x,y,z\n0,0,0,0\n0.02,1,0,0\n0.01,1,0,0\n0.03,1,0,0\n",
            "d",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("line 4"), "{e}");
    }

    #[test]
    fn missing_column_is_named() {
        let e = parse_demo_csv("t,x,y\n0,0,0\n", "d")
            .unwrap_err()
            .to_string();
        assert!(e.contains("`z`"), "{e}");
    }
}
