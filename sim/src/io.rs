//! Files written atomically (a temporary file beside the target, then a rename), and CSV data
//! read row by row with errors that name the file, line and column.

use crate::error::{Result, SimError};
use std::path::Path;

/// Writes `bytes` to `path` atomically (a reader never sees a half-written file); the one
/// implementation lives in `nao_kick_optim::io`, this adds the simulator's error type.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    nao_kick_optim::io::write_atomic(path, bytes).map_err(|source| SimError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// A CSV text with its header read; [`CsvData::rows`] then gives the data rows (line 2 on).
pub struct CsvData<'a> {
    file: String,
    header: Vec<String>,
    reader: csv::Reader<&'a [u8]>,
}

/// An error about line `line` of `file` (0: the file as a whole).
pub fn data_error(file: &str, line: usize, reason: String) -> SimError {
    SimError::Data {
        file: file.into(),
        line,
        reason,
    }
}

impl<'a> CsvData<'a> {
    /// Reads the header of `text`; `file` names it in errors.
    pub fn new(text: &'a str, file: &str) -> Result<Self> {
        let mut reader = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let header = reader
            .headers()
            .map_err(|e| data_error(file, 1, e.to_string()))?
            .iter()
            .map(str::to_string)
            .collect();
        Ok(CsvData {
            file: file.into(),
            header,
            reader,
        })
    }

    /// An error about line `line` of this file.
    pub fn error(&self, line: usize, reason: String) -> SimError {
        data_error(&self.file, line, reason)
    }

    /// The index of column `name`, if the header has it.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    /// The index of column `name`, or an error that lists the columns the format `needs`.
    pub fn require(&self, name: &str, needs: &str) -> Result<usize> {
        self.column(name)
            .ok_or_else(|| self.error(1, format!("missing column `{name}` (need {needs})")))
    }

    /// The data rows in order.
    pub fn rows(&mut self) -> impl Iterator<Item = Result<CsvRow<'_>>> + use<'_, 'a> {
        let file = self.file.as_str();
        self.reader.records().enumerate().map(move |(i, r)| {
            let line = i + 2;
            r.map(|record| CsvRow { file, line, record })
                .map_err(|e| data_error(file, line, e.to_string()))
        })
    }
}

/// One data row of a [`CsvData`].
pub struct CsvRow<'f> {
    file: &'f str,
    /// Its line in the file (the header is line 1).
    pub line: usize,
    record: csv::StringRecord,
}

impl CsvRow<'_> {
    /// An error about this row.
    pub fn error(&self, reason: String) -> SimError {
        data_error(self.file, self.line, reason)
    }

    /// The text of column `c` (named `name` in errors).
    pub fn field(&self, c: usize, name: &str) -> Result<&str> {
        self.record
            .get(c)
            .ok_or_else(|| self.error(format!("column `{name}` is missing")))
    }

    /// Column `c` as a finite number.
    pub fn number(&self, c: usize, name: &str) -> Result<f64> {
        let s = self.field(c, name)?;
        let v: f64 = s
            .parse()
            .map_err(|_| self.error(format!("column `{name}`: `{s}` is not a number")))?;
        if !v.is_finite() {
            return Err(self.error(format!("column `{name}` is {v}")));
        }
        Ok(v)
    }

    /// Column `c` as a trial number.
    pub fn trial(&self, c: usize) -> Result<u64> {
        let s = self.field(c, "trial")?;
        s.parse()
            .map_err(|_| self.error(format!("column `trial`: `{s}` is not a trial number")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_content_and_leaves_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/a.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "two");
        let names: Vec<_> = std::fs::read_dir(p.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }
}
