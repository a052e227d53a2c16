//! Deep checks of episodes and datasets for `heetr data validate`. Read-only: it reports, it never
//! repairs or deletes.

use std::path::{Path, PathBuf};

use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::dataset::Dataset;
use crate::error::DataError;
use crate::reader::EpisodeReader;
use crate::sampler::dataset_shapes;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    pub file: PathBuf,
    pub reason: String,
}

#[derive(Debug, Default)]
pub struct Report {
    pub files_checked: usize,
    pub problems: Vec<Problem>,
}

/// Checks one episode file: structure, every CRC, metadata, flags against counts, the complete
/// step sequence and every value.
pub fn check_episode(path: &Path) -> Result<EpisodeReader, DataError> {
    let reader = EpisodeReader::open(path)?;
    check_crcs(path, reader.bytes())?;
    reader.decode()?;
    Ok(reader)
}

fn check_crcs(path: &Path, bytes: &[u8]) -> Result<(), DataError> {
    let opts = LinearReaderOptions::default()
        .with_validate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true)
        .with_emit_chunks(false);
    let mut r = LinearReader::new_with_options(opts);
    let mut rest = bytes;
    while let Some(ev) = r.next_event() {
        match ev
            .map_err(|e| DataError::mcap(path, format!("CRC or structure check failed: {e}")))?
        {
            LinearReadEvent::ReadRequest(n) => {
                let n = n.min(rest.len());
                r.insert(n).copy_from_slice(&rest[..n]);
                r.notify_read(n);
                rest = &rest[n..];
            }
            LinearReadEvent::Record { .. } => {}
        }
    }
    Ok(())
}

/// Checks a file or every episode of a directory, plus cross-episode consistency.
pub fn validate_path(path: &Path) -> Result<Report, DataError> {
    let mut report = Report::default();
    if path.is_file() {
        report.files_checked = 1;
        if let Err(e) = check_episode(path) {
            report.problems.push(problem(path, e));
        }
        return Ok(report);
    }
    // The same listing as `Dataset::open` (hidden writer temp files are never episodes).
    let files: Vec<PathBuf> = crate::dataset::list_episode_files(path)?
        .into_iter()
        .map(|f| path.join(f.name))
        .collect();
    use rayon::prelude::*;
    let results: Vec<(PathBuf, Result<EpisodeReader, DataError>)> = files
        .par_iter()
        .map(|f| (f.clone(), check_episode(f)))
        .collect();
    report.files_checked = files.len();
    let mut ids = std::collections::HashMap::new();
    for (f, r) in &results {
        match r {
            Err(e) => report.problems.push(problem(f, clone_err(e))),
            Ok(r) => {
                if let Some(prev) = ids.insert(r.meta().info.episode_id.clone(), f.clone()) {
                    report.problems.push(Problem {
                        file: f.clone(),
                        reason: format!(
                            "episode id `{}` is also used by {}",
                            r.meta().info.episode_id,
                            prev.display()
                        ),
                    });
                }
            }
        }
    }
    // Shapes must agree across the episodes that opened; check them without the manifest so
    // validate never writes into the directory.
    if report.problems.is_empty() {
        let ds = Dataset::from_readers(path, results.into_iter().filter_map(|(_, r)| r.ok()));
        if let Err(e) = dataset_shapes(&ds) {
            report.problems.push(problem(path, e));
        }
    }
    Ok(report)
}

fn problem(file: &Path, e: DataError) -> Problem {
    let prefix = format!("{}: ", file.display());
    let msg = e.to_string();
    Problem {
        file: file.into(),
        reason: msg.strip_prefix(&prefix).unwrap_or(&msg).to_string(),
    }
}

fn clone_err(e: &DataError) -> DataError {
    DataError::Invalid(e.to_string())
}
