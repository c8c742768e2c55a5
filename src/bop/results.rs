//! BOP results CSV: `scene_id,im_id,obj_id,score,R,t,time` with R as 9 row-major values and t
//! as 3 values in mm, each space-separated; one header line (optional on input). Rows are
//! kept raw: a NaN or non-orthonormal R is the caller's per-estimate decision, not a parse
//! error.

use std::path::Path;

use crate::error::{Error, Result};
use crate::math::Pose;

/// The BOP results header.
pub const HEADER: &str = "scene_id,im_id,obj_id,score,R,t,time";

/// One row of a BOP results file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResultRow {
    pub scene_id: u32,
    pub im_id: u32,
    pub obj_id: u32,
    pub score: f32,
    /// R, row-major, as read (may be invalid).
    pub r: [f32; 9],
    /// t in mm, as read.
    pub t: [f32; 3],
    /// Seconds per image, −1 when unknown.
    pub time: f32,
}

impl ResultRow {
    /// The pose as given (not validated).
    pub fn pose(&self) -> Pose {
        Pose::from_row_major(self.r, self.t)
    }

    /// The same row with another pose.
    pub fn with_pose(&self, pose: &Pose) -> ResultRow {
        ResultRow {
            r: pose.rotation_row_major(),
            t: pose.translation.to_array(),
            ..*self
        }
    }
}

fn parse_floats<const N: usize>(
    path: &Path,
    line: usize,
    field: &str,
    s: &str,
) -> Result<[f32; N]> {
    let vals: Vec<&str> = s.split_whitespace().collect();
    let fld = format!("line {line}: {field}");
    if vals.len() != N {
        return Err(Error::parse(
            path,
            fld,
            format!("expected {N} space-separated numbers, found {}", vals.len()),
        ));
    }
    let mut out = [0.0f32; N];
    for (o, v) in out.iter_mut().zip(vals) {
        *o = v
            .parse()
            .map_err(|_| Error::parse(path, &fld, format!("{v:?} is not a number")))?;
    }
    Ok(out)
}

fn parse_int(path: &Path, line: usize, field: &str, s: &str) -> Result<u32> {
    s.trim().parse().map_err(|_| {
        Error::parse(
            path,
            format!("line {line}: {field}"),
            format!("{:?} is not a non-negative integer", s.trim()),
        )
    })
}

/// Parses a results file (lines numbered from 1 in errors).
pub fn parse_results(path: &Path, text: &str) -> Result<Vec<ResultRow>> {
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let n = i + 1;
        let line = line.trim();
        if line.is_empty() || (i == 0 && line.starts_with("scene_id")) {
            continue;
        }
        let cols: Vec<&str> = line.split(',').collect();
        if cols.len() != 7 {
            return Err(Error::parse(
                path,
                format!("line {n}"),
                format!("expected 7 columns ({HEADER}), found {}", cols.len()),
            ));
        }
        let score: f32 = cols[3]
            .trim()
            .parse()
            .map_err(|_| Error::parse(path, format!("line {n}: score"), "not a number"))?;
        let time: f32 = cols[6]
            .trim()
            .parse()
            .map_err(|_| Error::parse(path, format!("line {n}: time"), "not a number"))?;
        rows.push(ResultRow {
            scene_id: parse_int(path, n, "scene_id", cols[0])?,
            im_id: parse_int(path, n, "im_id", cols[1])?,
            obj_id: parse_int(path, n, "obj_id", cols[2])?,
            score,
            r: parse_floats(path, n, "R", cols[4])?,
            t: parse_floats(path, n, "t", cols[5])?,
            time,
        });
    }
    Ok(rows)
}

/// Reads a results file.
pub fn read_results(path: &Path) -> Result<Vec<ResultRow>> {
    let bytes = crate::io::read(path)?;
    let text =
        String::from_utf8(bytes).map_err(|_| Error::parse(path, "encoding", "not UTF-8 text"))?;
    parse_results(path, &text)
}

fn join(v: &[f32]) -> String {
    v.iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join(" ")
}

/// Writes rows with the header to `w`.
fn write_rows(w: &mut dyn std::io::Write, rows: &[ResultRow]) -> std::io::Result<()> {
    writeln!(w, "{HEADER}")?;
    for r in rows {
        writeln!(
            w,
            "{},{},{},{},{},{},{}",
            r.scene_id,
            r.im_id,
            r.obj_id,
            r.score,
            join(&r.r),
            join(&r.t),
            r.time
        )?;
    }
    Ok(())
}

/// Formats rows with the header.
pub fn format_results(rows: &[ResultRow]) -> String {
    let mut bytes = Vec::with_capacity(64 + rows.len() * 160);
    write_rows(&mut bytes, rows).expect("writing to memory");
    String::from_utf8(bytes).expect("formatted text")
}

/// Writes a results file atomically, streaming.
pub fn write_results(path: &Path, rows: &[ResultRow]) -> Result<()> {
    crate::io::write_atomic_with(path, |w| write_rows(w, rows))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors_name_line_and_field() {
        let row = ResultRow {
            scene_id: 1,
            im_id: 2,
            obj_id: 3,
            score: 0.5,
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            t: [1.5, -2.0, 600.25],
            time: -1.0,
        };
        let text = format_results(&[row, row]);
        let back = parse_results(Path::new("x.csv"), &text).unwrap();
        assert_eq!(back, vec![row, row]);
        let bad = text.replace("600.25", "600.25 7");
        let e = parse_results(Path::new("x.csv"), &bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.csv: line 2: t"), "{e}");
        let nan = text.replace("1 0 0 0 1 0 0 0 1", "NaN 0 0 0 1 0 0 0 1");
        assert!(parse_results(Path::new("x.csv"), &nan).unwrap()[0].r[0].is_nan());
    }
}
