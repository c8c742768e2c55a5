//! The run's journal, `<out>/certificates.jsonl.partial` (docs/ARCHITECTURE.md §11): the records
//! of each batch of images are appended as the batch finishes, so a run holds no records while
//! it runs, and an interrupted run continues where it stopped (`--resume`).
//!
//! Format, one JSON object per line:
//! - a header `{"journal":1,"run":"<fingerprint>"}`: the fingerprint hashes everything that
//!   decides the outputs (mode, method, backend, resolved parameters, shard, subsample, batch
//!   size, the estimates and keypoints as parsed), so a journal is never continued by a run
//!   that would have written something else;
//! - per batch, its records (as in `certificates.jsonl`), then a marker
//!   `{"batch":b,"records":k,"read_s":…,"wait_s":…,"correct_s":…,"certify_s":…}` (the batch's
//!   time split).
//!
//! A batch counts only once its marker follows its `k` records: whatever a kill leaves after
//! the last marker (a torn line, half a batch) is cut off when the run resumes. Each batch is
//! one `write` of the whole batch's text followed by a flush; the journal survives a killed
//! process, not necessarily a power loss (it is not fsynced). The name ends in `.partial`, so
//! `eval`, `merge` and `render`, which read `certificates.jsonl`, never take it for a complete
//! file, and they refuse a folder that holds one (its other outputs may be an earlier run's).

use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Seek, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::records::CertificateRecord;
use crate::error::{Error, Result};

/// The journal's file name inside the output folder.
pub const JOURNAL_NAME: &str = "certificates.jsonl.partial";

/// The journal of the run writing into `out`.
pub fn journal_path(out: &Path) -> PathBuf {
    out.join(JOURNAL_NAME)
}

/// An error when `dir` holds the journal of an interrupted run: the outputs beside it are not
/// that run's (they are missing, or an earlier run's).
pub fn refuse_interrupted(dir: &Path) -> Result<()> {
    let journal = journal_path(dir);
    if journal.exists() {
        return Err(Error::invalid(
            dir.display().to_string(),
            JOURNAL_NAME,
            "an interrupted run's journal: its outputs are not complete (finish it with the same command and --resume)",
        ));
    }
    Ok(())
}

/// 64-bit FNV-1a, the fingerprint's hash (stable across builds and platforms).
#[derive(Clone, Copy, Debug)]
pub struct Fingerprint(u64);

impl Default for Fingerprint {
    fn default() -> Self {
        Fingerprint(0xcbf2_9ce4_8422_2325)
    }
}

impl Fingerprint {
    /// Adds `bytes`, preceded by their length (so `"ab","c"` and `"a","bc"` differ).
    pub fn add(&mut self, bytes: &[u8]) -> &mut Self {
        for b in (bytes.len() as u64).to_le_bytes().iter().chain(bytes) {
            self.0 ^= u64::from(*b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
        self
    }

    pub fn hex(&self) -> String {
        format!("{:016x}", self.0)
    }
}

#[derive(Serialize, Deserialize)]
struct Header {
    journal: u32,
    run: String,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct BatchEnd {
    batch: usize,
    records: usize,
    #[serde(flatten)]
    seconds: Seconds,
}

/// Where a run's time goes, in seconds: reading (decoding depth and masks, matching,
/// back-projecting; on a reader thread, overlapped with the rest), waiting for the reader
/// (the part of reading that was not overlapped), correcting, certifying (the backend's work
/// and the CPU baselines).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Seconds {
    pub read_s: f64,
    pub wait_s: f64,
    pub correct_s: f64,
    pub certify_s: f64,
}

impl std::ops::AddAssign for Seconds {
    fn add_assign(&mut self, o: Seconds) {
        self.read_s += o.read_s;
        self.wait_s += o.wait_s;
        self.correct_s += o.correct_s;
        self.certify_s += o.certify_s;
    }
}

#[derive(Deserialize)]
#[serde(untagged)]
enum Line {
    Batch(BatchEnd),
    Record(Box<CertificateRecord>),
}

/// What an earlier, interrupted run of the same command finished (its records stay in the
/// journal until the outputs are written).
#[derive(Debug, Default)]
pub struct Resumed {
    /// Batches complete (the run continues with batch `batches`).
    pub batches: usize,
    /// The time those batches took.
    pub seconds: Seconds,
}

/// The open journal of a running run.
pub struct Journal {
    path: PathBuf,
    file: File,
    batches: usize,
}

impl Journal {
    /// Starts a new journal for run `fingerprint` (replacing any earlier one).
    pub fn create(out: &Path, fingerprint: &Fingerprint) -> Result<Journal> {
        std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
        let path = journal_path(out);
        let mut file = File::create(&path).map_err(|e| Error::io(&path, e))?;
        let header = Header {
            journal: 1,
            run: fingerprint.hex(),
        };
        let line = serde_json::to_string(&header).expect("serialisable") + "\n";
        file.write_all(line.as_bytes())
            .and_then(|_| file.flush())
            .map_err(|e| Error::io(&path, e))?;
        Ok(Journal {
            path,
            file,
            batches: 0,
        })
    }

    /// Opens the journal in `out` to continue it: the complete batches it holds, and the journal
    /// cut after the last of them. No journal there: a new one (nothing resumed). A journal of
    /// another run (a different fingerprint) is an error.
    pub fn resume(out: &Path, fingerprint: &Fingerprint) -> Result<(Journal, Resumed)> {
        let path = journal_path(out);
        if !path.exists() {
            return Ok((Journal::create(out, fingerprint)?, Resumed::default()));
        }
        let (resumed, keep) = read_complete(&path, fingerprint, |_| ())?;
        if keep == 0 {
            return Ok((Journal::create(out, fingerprint)?, resumed));
        }
        let file = OpenOptions::new()
            .write(true)
            .open(&path)
            .map_err(|e| Error::io(&path, e))?;
        file.set_len(keep as u64).map_err(|e| Error::io(&path, e))?;
        let mut journal = Journal {
            path,
            file,
            batches: resumed.batches,
        };
        journal
            .file
            .seek(std::io::SeekFrom::End(0))
            .map_err(|e| Error::io(&journal.path, e))?;
        Ok((journal, resumed))
    }

    /// Batches written so far (with those resumed).
    pub fn batches(&self) -> usize {
        self.batches
    }

    /// Appends one batch's records and its marker, in one write.
    pub fn append(&mut self, records: &[CertificateRecord], seconds: Seconds) -> Result<()> {
        let mut text = super::records::format_records(records);
        let end = BatchEnd {
            batch: self.batches,
            records: records.len(),
            seconds,
        };
        text.push_str(&serde_json::to_string(&end).expect("serialisable"));
        text.push('\n');
        self.file
            .write_all(text.as_bytes())
            .and_then(|_| self.file.flush())
            .map_err(|e| Error::io(&self.path, e))?;
        self.batches += 1;
        Ok(())
    }

    /// Every record of the complete batches, in journal order.
    pub fn records(&self, fingerprint: &Fingerprint) -> Result<Vec<CertificateRecord>> {
        let mut records = Vec::new();
        read_complete(&self.path, fingerprint, |batch| records.append(batch))?;
        Ok(records)
    }

    /// Removes the journal once the run's outputs are written.
    pub fn remove(self) -> Result<()> {
        drop(self.file);
        std::fs::remove_file(&self.path).map_err(|e| Error::io(&self.path, e))
    }
}

/// The complete batches of the journal at `path`, each batch's records handed to `batch` in
/// order, and the length of the text they take (with the header). Read line by line: at most
/// one batch's records are held here.
fn read_complete(
    path: &Path,
    fingerprint: &Fingerprint,
    mut take: impl FnMut(&mut Vec<CertificateRecord>),
) -> Result<(Resumed, usize)> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let mut reader = BufReader::new(file);
    let mut line = Vec::new();
    let mut next_line = |line: &mut Vec<u8>| -> Result<bool> {
        line.clear();
        reader
            .read_until(b'\n', line)
            .map_err(|e| Error::io(path, e))?;
        // Only a complete line counts: a kill may leave the last one torn.
        Ok(line.ends_with(b"\n"))
    };
    if !next_line(&mut line)? {
        // Killed before its header was out: nothing done.
        return Ok((Resumed::default(), 0));
    }
    let header = serde_json::from_slice::<Header>(&line).ok();
    let Some(header) = header.filter(|h| h.journal == 1) else {
        return Err(Error::parse(
            path,
            "line 1",
            "not a certipose journal header (remove the file to start over)",
        ));
    };
    if header.run != fingerprint.hex() {
        return Err(Error::invalid(
            path.display().to_string(),
            "run",
            format!(
                "the journal is of another run (fingerprint {}, this run's {}): the options, the parameters, the backend or the predictions differ; run without --resume to start over",
                header.run,
                fingerprint.hex()
            ),
        ));
    }
    let mut keep = line.len();
    let mut taken = keep;
    let mut resumed = Resumed::default();
    let mut batch = Vec::new();
    while next_line(&mut line)? {
        taken += line.len();
        match serde_json::from_slice::<Line>(&line) {
            Ok(Line::Record(r)) => batch.push(*r),
            Ok(Line::Batch(end)) if end.batch == resumed.batches && end.records == batch.len() => {
                take(&mut batch);
                batch.clear();
                resumed.batches += 1;
                resumed.seconds += end.seconds;
                keep = taken;
            }
            _ => break,
        }
    }
    Ok((resumed, keep))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprint_separates_fields_and_is_stable() {
        let hex = |parts: &[&[u8]]| {
            let mut f = Fingerprint::default();
            for p in parts {
                f.add(p);
            }
            f.hex()
        };
        assert_ne!(hex(&[b"ab", b"c"]), hex(&[b"a", b"bc"]));
        assert_ne!(hex(&[b"a"]), hex(&[b"b"]));
        // Fixed value: a journal written by one build resumes under another.
        assert_eq!(hex(&[]), "cbf29ce484222325");
        assert_eq!(hex(&[b""]), hex(&[b""]));
        assert_ne!(hex(&[b""]), hex(&[]));
    }
}
