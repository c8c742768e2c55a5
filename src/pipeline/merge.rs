//! `certipose merge`: joins the output folders of `correct --shard i/N` runs into the output an
//! unsharded run would have written. `certificates.jsonl` rows are sorted by (estimator, row);
//! the lines of each shard's `corrected_<k>.csv` follow its records of estimator k, so they
//! are put back in input-row order; `ensemble.csv` rows are stably sorted by image (every
//! image lives in exactly one shard, so each image's rows keep their order). Two shards with
//! the same estimate are an error (overlapping shards or a folder given twice).

use std::path::{Path, PathBuf};

use super::records::{read_records, write_records, CertificateRecord};
use crate::bop::{read_results, write_results, ResultRow};
use crate::error::{Error, Result};

/// Merges `shards` (output folders) into `out`; returns the files written.
pub fn merge_shards(shards: &[PathBuf], out: &Path) -> Result<Vec<PathBuf>> {
    if shards.is_empty() {
        return Err(Error::invalid("merge", "shard folders", "none given"));
    }
    let mut records: Vec<CertificateRecord> = Vec::new();
    let mut corrected: Vec<Vec<(usize, ResultRow)>> = Vec::new();
    let mut ensemble: Vec<ResultRow> = Vec::new();
    let mut has_corrected = None;
    for dir in shards {
        let recs = read_records(&dir.join("certificates.jsonl"))?;
        let ensemble_path = dir.join("ensemble.csv");
        let corrects = ensemble_path.exists();
        if *has_corrected.get_or_insert(corrects) != corrects {
            return Err(Error::invalid(
                dir.display().to_string(),
                "ensemble.csv",
                "some shards are `correct` runs and some are `certify` runs",
            ));
        }
        if corrects {
            let estimators = recs.iter().map(|r| r.estimator + 1).max().unwrap_or(0);
            let mut k = 0;
            loop {
                let path = dir.join(format!("corrected_{k}.csv"));
                if !path.exists() {
                    if k < estimators {
                        return Err(Error::io(
                            &path,
                            std::io::Error::new(std::io::ErrorKind::NotFound, "missing"),
                        ));
                    }
                    break;
                }
                let rows = read_results(&path)?;
                let recs_k: Vec<&CertificateRecord> =
                    recs.iter().filter(|r| r.estimator == k).collect();
                if recs_k.len() != rows.len() {
                    return Err(Error::parse(
                        &path,
                        "rows",
                        format!(
                            "{} rows but certificates.jsonl has {} records of estimator {k}",
                            rows.len(),
                            recs_k.len()
                        ),
                    ));
                }
                if corrected.len() <= k {
                    corrected.resize(k + 1, Vec::new());
                }
                corrected[k].extend(recs_k.iter().map(|r| r.row).zip(rows));
                k += 1;
            }
            ensemble.extend(read_results(&ensemble_path)?);
        }
        records.extend(recs);
    }
    records.sort_by_key(|r| (r.estimator, r.row));
    if let Some(w) = records
        .windows(2)
        .find(|w| (w[0].estimator, w[0].row) == (w[1].estimator, w[1].row))
    {
        return Err(Error::invalid(
            "merge",
            "shards",
            format!(
                "estimator {} row {} appears in two shards (overlapping shards?)",
                w[0].estimator, w[0].row
            ),
        ));
    }
    let mut written = Vec::new();
    for (k, rows) in corrected.iter_mut().enumerate() {
        rows.sort_by_key(|(row, _)| *row);
        let path = out.join(format!("corrected_{k}.csv"));
        write_results(&path, &rows.iter().map(|(_, r)| *r).collect::<Vec<_>>())?;
        written.push(path);
    }
    if has_corrected == Some(true) {
        ensemble.sort_by_key(|r| (r.scene_id, r.im_id));
        let path = out.join("ensemble.csv");
        write_results(&path, &ensemble)?;
        written.push(path);
        written.extend(super::pseudo_labels::write_pseudo_labels(out, &records)?);
    }
    let path = out.join("certificates.jsonl");
    write_records(&path, &records)?;
    written.push(path);
    Ok(written)
}
