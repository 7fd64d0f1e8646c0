//! The files of a run: append-only CSVs whose lengths a checkpoint records
//! (so a resumed run truncates what followed the checkpoint and writes it
//! again, byte for byte), and atomic whole-file writes.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Errors writing or reading run files; they carry the path.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {source}")]
pub struct FileError {
    pub path: PathBuf,
    #[source]
    pub source: std::io::Error,
}

fn ctx(path: &Path) -> impl FnOnce(std::io::Error) -> FileError + '_ {
    move |source| FileError {
        path: path.to_path_buf(),
        source,
    }
}

/// Write `bytes` to `path` atomically: a temporary file in the same folder,
/// flushed and synced, then renamed over `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    {
        let mut f = File::create(&tmp).map_err(ctx(&tmp))?;
        f.write_all(bytes).map_err(ctx(&tmp))?;
        f.sync_all().map_err(ctx(&tmp))?;
    }
    std::fs::rename(&tmp, path).map_err(ctx(path))
}

/// An append-only CSV file with a fixed header. Rows are buffered and
/// reach the file at each [`Csv::sync`] (every checkpoint), when the buffer
/// fills, and when the `Csv` is dropped: a killed run loses only rows that
/// followed its last checkpoint, which a resumed run truncates and writes
/// again anyway.
pub struct Csv {
    path: PathBuf,
    file: BufWriter<File>,
    len: u64,
}

/// Bytes of rows held before they are written (a few hundred of CMA-ES's
/// rows; one write instead of one per row).
const CSV_BUFFER: usize = 64 * 1024;

impl Csv {
    /// Create `path` with `header` (a new run), or reopen it truncated to
    /// `resume_len` bytes (a resumed run; `None` means new).
    pub fn open(path: &Path, header: &[&str], resume_len: Option<u64>) -> Result<Self, FileError> {
        match resume_len {
            None => {
                let mut file = File::create(path).map_err(ctx(path))?;
                let line = format!("{}\n", header.join(","));
                file.write_all(line.as_bytes()).map_err(ctx(path))?;
                Ok(Self {
                    path: path.to_path_buf(),
                    file: BufWriter::with_capacity(CSV_BUFFER, file),
                    len: line.len() as u64,
                })
            }
            Some(len) => {
                let file = OpenOptions::new()
                    .write(true)
                    .open(path)
                    .map_err(ctx(path))?;
                let actual = file.metadata().map_err(ctx(path))?.len();
                if actual < len {
                    return Err(FileError {
                        path: path.to_path_buf(),
                        source: std::io::Error::new(
                            std::io::ErrorKind::UnexpectedEof,
                            format!("is {actual} bytes, shorter than the checkpoint's {len}: the run folder was changed"),
                        ),
                    });
                }
                file.set_len(len).map_err(ctx(path))?;
                use std::io::Seek;
                let mut file = file;
                file.seek(std::io::SeekFrom::Start(len))
                    .map_err(ctx(path))?;
                Ok(Self {
                    path: path.to_path_buf(),
                    file: BufWriter::with_capacity(CSV_BUFFER, file),
                    len,
                })
            }
        }
    }

    /// Append one row; fields are written as given.
    pub fn row(&mut self, fields: &[String]) -> Result<(), FileError> {
        let mut len = 0;
        for (i, field) in fields.iter().enumerate() {
            let sep: &[u8] = if i == 0 { b"" } else { b"," };
            self.file.write_all(sep).map_err(ctx(&self.path))?;
            self.file
                .write_all(field.as_bytes())
                .map_err(ctx(&self.path))?;
            len += sep.len() + field.len();
        }
        self.file.write_all(b"\n").map_err(ctx(&self.path))?;
        self.len += len as u64 + 1;
        Ok(())
    }

    /// Bytes in the file so far, header included (what a checkpoint records).
    pub fn bytes_written(&self) -> u64 {
        self.len
    }

    /// Flush to the OS and disk (before a checkpoint is written).
    pub fn sync(&mut self) -> Result<(), FileError> {
        self.file.flush().map_err(ctx(&self.path))?;
        self.file.get_ref().sync_data().map_err(ctx(&self.path))
    }
}

/// A float as CSV text: shortest round-trip form; NaN as empty.
pub fn num(x: f64) -> String {
    if x.is_nan() {
        String::new()
    } else {
        format!("{x}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resume_truncates_to_the_checkpointed_length() {
        let dir = std::env::temp_dir().join(format!("csv-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.csv");
        let mut c = Csv::open(&p, &["x", "y"], None).unwrap();
        c.row(&["1".into(), "2".into()]).unwrap();
        let mark = c.bytes_written();
        c.row(&["3".into(), "4".into()]).unwrap();
        c.sync().unwrap();
        drop(c);
        let mut c = Csv::open(&p, &["x", "y"], Some(mark)).unwrap();
        c.row(&["5".into(), "6".into()]).unwrap();
        c.sync().unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "x,y\n1,2\n5,6\n");
        assert!(
            Csv::open(&p, &["x"], Some(1_000)).is_err(),
            "a shorter file is refused"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn rows_reach_the_file_at_sync_and_when_dropped() {
        let dir = std::env::temp_dir().join(format!("csv-buf-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("b.csv");
        let mut c = Csv::open(&p, &["a", "b", "c"], None).unwrap();
        c.row(&["1".into(), "".into(), "3".into()]).unwrap();
        c.sync().unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "a,b,c\n1,,3\n");
        assert_eq!(c.bytes_written(), 11);
        c.row(&["4".into(), "5".into(), "6".into()]).unwrap();
        assert_eq!(c.bytes_written(), 17, "counted when buffered");
        drop(c);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "a,b,c\n1,,3\n4,5,6\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn atomic_write_replaces_whole_files() {
        let dir = std::env::temp_dir().join(format!("atomic-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("c.json");
        write_atomic(&p, b"first").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        assert_eq!(
            std::fs::read_dir(&dir).unwrap().count(),
            1,
            "no temporary left"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn numbers_round_trip() {
        let x = 0.1 + 0.2;
        assert_eq!(num(x).parse::<f64>().unwrap(), x);
        assert_eq!(num(f64::NAN), "");
    }
}
