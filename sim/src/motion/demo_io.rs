//! Reading demonstrations from CSV: columns `t,x,y,z`, optionally `vx,vy,vz,ax,ay,az`.

use super::dmp::Demonstration;
use crate::error::{Result, SimError};
use crate::io::{data_error, CsvData};
use std::path::Path;

/// Parses a demonstration CSV; `file` names it in errors (which give the line).
pub fn parse_demo_csv(text: &str, file: &str) -> Result<Demonstration> {
    let mut csv = CsvData::new(text, file)?;
    let need = |name: &str| csv.require(name, "t,x,y,z");
    let (ct, cx, cy, cz) = (need("t")?, need("x")?, need("y")?, need("z")?);
    let vel = [csv.column("vx"), csv.column("vy"), csv.column("vz")];
    let acc = [csv.column("ax"), csv.column("ay"), csv.column("az")];
    let has_vel = vel.iter().all(Option::is_some);
    let has_acc = acc.iter().all(Option::is_some);
    if vel.iter().any(Option::is_some) && !has_vel {
        return Err(csv.error(1, "velocity columns must be all of vx,vy,vz".into()));
    }
    if acc.iter().any(Option::is_some) && !has_acc {
        return Err(csv.error(1, "acceleration columns must be all of ax,ay,az".into()));
    }
    let mut demo = Demonstration {
        yd: has_vel.then(Vec::new),
        ydd: has_acc.then(Vec::new),
        ..Default::default()
    };
    for row in csv.rows() {
        let row = row?;
        let get = |c: usize, name: &str| row.number(c, name);
        let t = get(ct, "t")?;
        if let Some(prev) = demo.t.last() {
            if t <= *prev {
                return Err(row.error(format!("time {t} does not increase (previous {prev})")));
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
        return Err(data_error(
            file,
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
