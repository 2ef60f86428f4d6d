//! Following a file as another program writes it (`tail -f`, with the
//! cases `tail` gets wrong handled).
//!
//! A [`Follower`] reads the bytes a file gains and hands out complete lines
//! (a line ends at `\n`; a trailing `\r` is dropped; the bytes after the
//! last `\n` wait for the rest of their line). At every poll it checks that
//! the file is still the one it has been reading:
//!
//! - **replaced** (another file now has the name: a new inode on Unix),
//! - **truncated** (shorter than what was read),
//! - **rewritten** (the last bytes read are no longer there).
//!
//! In each case it compares the file's first bytes with everything read so
//! far (a CRC-32 of the bytes and their count). When they are the same, the
//! writer saved the same content again (perhaps with more after it): the
//! follower goes on after the bytes it has read, and no line is read twice.
//! When they differ the content is new: the follower reads the file from
//! its start, and says so ([`FollowItem::Restarted`]) so that its reader
//! can restart its decoding and drop the breaths it has already passed.
//! Either way the change is reported ([`FollowItem::Changed`]) for the
//! journal.

use std::fs::File;
use std::io::{self, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// The most bytes read from a file in one poll.
const MAX_READ_PER_POLL: u64 = 4 * 1024 * 1024;

/// The bytes kept from the end of what was read, checked at every poll.
const TAIL_BYTES: usize = 4096;

/// What a poll found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum FollowItem {
    /// A complete line (without its line end), lossily decoded, and its
    /// 1-based number in the file.
    Line {
        /// 1-based line number.
        number: u64,
        /// The text.
        text: String,
    },
    /// A line longer than the limit (its start, cut), skipped to its end.
    TooLong {
        /// 1-based line number.
        number: u64,
        /// The first bytes, lossily decoded, ending in `...`.
        start: String,
        /// Bytes read of it before it was cut.
        len: usize,
    },
    /// The file changed under the follower; what happened, in words.
    Changed(String),
    /// The file's content is new: lines are read again from its start.
    Restarted,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct FileId {
    dev: u64,
    ino: u64,
}

#[cfg(unix)]
fn file_id(meta: &std::fs::Metadata) -> Option<FileId> {
    use std::os::unix::fs::MetadataExt;
    Some(FileId {
        dev: meta.dev(),
        ino: meta.ino(),
    })
}

#[cfg(not(unix))]
fn file_id(_meta: &std::fs::Metadata) -> Option<FileId> {
    None
}

/// A file being followed.
#[derive(Debug)]
pub(crate) struct Follower {
    path: PathBuf,
    id: Option<FileId>,
    /// Bytes of the file read so far.
    pos: u64,
    /// CRC-32 of those bytes.
    crc: crc32fast::Hasher,
    /// The last bytes read (at most [`TAIL_BYTES`]).
    tail: Vec<u8>,
    /// Bytes after the last line end.
    partial: Vec<u8>,
    /// The current line is over the limit: drop bytes to its end.
    discarding: Option<(u64, String, usize)>,
    /// Lines handed out (the number of the next one is this plus one).
    lines: u64,
    max_line_bytes: usize,
    /// The file was missing at the last poll (reported once).
    missing: bool,
    /// A save of the same content has been reported (later ones are not:
    /// a writer that saves the whole file at every row would report one
    /// per row).
    resave_reported: bool,
}

impl Follower {
    /// Follow `path` from its start (`from_end = false`) or from its
    /// current end. A file that does not exist yet is read from its start
    /// when it appears.
    pub(crate) fn new(path: &Path, from_end: bool, max_line_bytes: usize) -> io::Result<Self> {
        let mut f = Self {
            path: path.to_path_buf(),
            id: None,
            pos: 0,
            crc: crc32fast::Hasher::new(),
            tail: Vec::new(),
            partial: Vec::new(),
            discarding: None,
            lines: 0,
            max_line_bytes: max_line_bytes.max(1),
            missing: false,
            resave_reported: false,
        };
        if from_end {
            match std::fs::metadata(path) {
                Ok(meta) => {
                    f.id = file_id(&meta);
                    f.skip_to(meta.len())?;
                }
                Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                Err(e) => return Err(e),
            }
        }
        Ok(f)
    }

    /// The file followed.
    pub(crate) fn path(&self) -> &Path {
        &self.path
    }

    /// Take the first `len` bytes as read without handing out their lines
    /// (they count for the line numbers and the change checks).
    fn skip_to(&mut self, len: u64) -> io::Result<()> {
        let mut file = File::open(&self.path)?;
        let mut buf = Vec::new();
        (&mut file).take(len).read_to_end(&mut buf)?;
        self.consume(&buf, &mut Vec::new(), true);
        Ok(())
    }

    /// The lines read by [`Self::new`] with `from_end` (none otherwise) are
    /// not handed out; this reads them again, for a decoder that must see
    /// the header of a file followed from its end.
    pub(crate) fn lines_before(&self) -> io::Result<Vec<String>> {
        if self.pos == 0 {
            return Ok(Vec::new());
        }
        let mut buf = Vec::new();
        File::open(&self.path)?
            .take(self.pos)
            .read_to_end(&mut buf)?;
        let complete = buf.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
        Ok(buf[..complete]
            .split_inclusive(|&b| b == b'\n')
            .map(|l| {
                let l = l.strip_suffix(b"\n").unwrap_or(l);
                let l = l.strip_suffix(b"\r").unwrap_or(l);
                String::from_utf8_lossy(l).into_owned()
            })
            .collect())
    }

    fn consume(&mut self, bytes: &[u8], out: &mut Vec<FollowItem>, silent: bool) {
        self.crc.update(bytes);
        self.pos += bytes.len() as u64;
        if bytes.len() >= TAIL_BYTES {
            self.tail.clear();
            self.tail
                .extend_from_slice(&bytes[bytes.len() - TAIL_BYTES..]);
        } else {
            self.tail.extend_from_slice(bytes);
            let excess = self.tail.len().saturating_sub(TAIL_BYTES);
            self.tail.drain(..excess);
        }
        for &b in bytes {
            if b == b'\n' {
                self.lines += 1;
                if let Some((number, start, len)) = self.discarding.take() {
                    if !silent {
                        out.push(FollowItem::TooLong { number, start, len });
                    }
                } else {
                    let line = std::mem::take(&mut self.partial);
                    if !silent {
                        let line = line.strip_suffix(b"\r").unwrap_or(&line);
                        out.push(FollowItem::Line {
                            number: self.lines,
                            text: String::from_utf8_lossy(line).into_owned(),
                        });
                    }
                }
                self.partial.clear();
            } else if let Some((_, _, len)) = self.discarding.as_mut() {
                *len += 1;
            } else {
                self.partial.push(b);
                if self.partial.len() > self.max_line_bytes {
                    let cut = &self.partial[..self.partial.len().min(80)];
                    let start = format!("{}...", String::from_utf8_lossy(cut));
                    self.discarding = Some((self.lines + 1, start, self.partial.len()));
                    self.partial.clear();
                }
            }
        }
    }

    fn restart(&mut self, id: Option<FileId>) {
        self.id = id;
        self.pos = 0;
        self.crc = crc32fast::Hasher::new();
        self.tail.clear();
        self.partial.clear();
        self.discarding = None;
        self.lines = 0;
    }

    /// Whether the file's first `self.pos` bytes are the bytes read.
    fn same_prefix(&self, file: &mut File, len: u64) -> io::Result<bool> {
        if len < self.pos {
            return Ok(false);
        }
        file.seek(SeekFrom::Start(0))?;
        let mut crc = crc32fast::Hasher::new();
        let mut left = self.pos;
        let mut buf = vec![0u8; 64 * 1024];
        while left > 0 {
            let want = left.min(buf.len() as u64) as usize;
            let n = file.read(&mut buf[..want])?;
            if n == 0 {
                return Ok(false);
            }
            crc.update(&buf[..n]);
            left -= n as u64;
        }
        Ok(crc.finalize() == self.crc.clone().finalize())
    }

    /// Whether the bytes before `self.pos` end with the tail read.
    fn tail_intact(&self, file: &mut File) -> io::Result<bool> {
        let n = self.tail.len() as u64;
        if n == 0 {
            return Ok(true);
        }
        file.seek(SeekFrom::Start(self.pos - n))?;
        let mut buf = vec![0u8; self.tail.len()];
        file.read_exact(&mut buf)?;
        Ok(buf == self.tail)
    }

    /// Read what the file gained since the last poll, checking first that
    /// it is still the file read so far. A missing file is reported once
    /// and waited for.
    ///
    /// # Errors
    /// An I/O error other than the file being missing.
    pub(crate) fn poll(&mut self, out: &mut Vec<FollowItem>) -> io::Result<()> {
        let mut file = match File::open(&self.path) {
            Ok(f) => f,
            Err(e) if e.kind() == io::ErrorKind::NotFound => {
                if !self.missing && self.pos > 0 {
                    out.push(FollowItem::Changed(format!(
                        "{} disappeared after {} bytes; waiting for it to come back",
                        self.path.display(),
                        self.pos
                    )));
                }
                self.missing = true;
                return Ok(());
            }
            Err(e) => return Err(e),
        };
        let meta = file.metadata()?;
        let id = file_id(&meta);
        let len = meta.len();
        self.missing = false;
        let what = if self.pos == 0 {
            None
        } else if self.id.is_some() && id != self.id {
            Some("was replaced by another file")
        } else if len < self.pos {
            Some("was truncated")
        } else if !self.tail_intact(&mut file)? {
            Some("was rewritten")
        } else {
            None
        };
        if self.pos == 0 {
            self.id = id;
        }
        if let Some(what) = what {
            if self.same_prefix(&mut file, len)? {
                if !self.resave_reported {
                    self.resave_reported = true;
                    out.push(FollowItem::Changed(format!(
                        "{} {what}; its first {} bytes are the ones already read, so reading goes on after them (later saves of the same content are not reported)",
                        self.path.display(),
                        self.pos
                    )));
                }
                self.id = id;
            } else {
                out.push(FollowItem::Changed(format!(
                    "{} {what} with other content (now {len} bytes; {} had been read); reading it again from its start, without the breaths already read",
                    self.path.display(),
                    self.pos
                )));
                out.push(FollowItem::Restarted);
                self.restart(id);
            }
        }
        let len = file.metadata()?.len();
        if len <= self.pos {
            return Ok(());
        }
        file.seek(SeekFrom::Start(self.pos))?;
        let mut buf = Vec::new();
        file.take((len - self.pos).min(MAX_READ_PER_POLL))
            .read_to_end(&mut buf)?;
        self.consume(&buf, out, false);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use std::io::Write;

    use super::*;

    fn lines(items: &[FollowItem]) -> Vec<String> {
        items
            .iter()
            .filter_map(|i| match i {
                FollowItem::Line { text, .. } => Some(text.clone()),
                _ => None,
            })
            .collect()
    }

    fn poll(f: &mut Follower) -> Vec<FollowItem> {
        let mut out = Vec::new();
        f.poll(&mut out).unwrap();
        out
    }

    fn append(path: &Path, text: &str) {
        let mut file = std::fs::OpenOptions::new()
            .append(true)
            .create(true)
            .open(path)
            .unwrap();
        file.write_all(text.as_bytes()).unwrap();
    }

    #[test]
    fn hands_out_complete_lines_as_the_file_grows() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.txt");
        let mut f = Follower::new(&p, false, 1000).unwrap();
        assert!(poll(&mut f).is_empty(), "a missing file is waited for");
        append(&p, "a\r\nb");
        assert_eq!(lines(&poll(&mut f)), ["a"]);
        append(&p, "c\n");
        let out = poll(&mut f);
        assert_eq!(
            out,
            [FollowItem::Line {
                number: 2,
                text: "bc".into()
            }]
        );
        assert!(poll(&mut f).is_empty());
    }

    #[test]
    fn from_the_end_skips_what_is_there_but_can_show_it() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.txt");
        append(&p, "header\nold 1\nold 2\npart");
        let mut f = Follower::new(&p, true, 1000).unwrap();
        assert_eq!(f.lines_before().unwrap(), ["header", "old 1", "old 2"]);
        assert!(poll(&mut f).is_empty());
        append(&p, "ial\nnew\n");
        // A line is handed out when its line end arrives: the one being
        // written when following started is new.
        let out = poll(&mut f);
        assert_eq!(
            out,
            [
                FollowItem::Line {
                    number: 4,
                    text: "partial".into()
                },
                FollowItem::Line {
                    number: 5,
                    text: "new".into()
                }
            ]
        );
    }

    #[test]
    fn a_file_saved_again_with_the_same_start_is_not_read_twice() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.txt");
        append(&p, "one\ntwo\n");
        let mut f = Follower::new(&p, false, 1000).unwrap();
        assert_eq!(lines(&poll(&mut f)), ["one", "two"]);
        // Written anew (a new inode) with the same content and one line more.
        let tmp = dir.path().join("f.tmp");
        std::fs::write(&tmp, "one\ntwo\nthree\n").unwrap();
        std::fs::rename(&tmp, &p).unwrap();
        let out = poll(&mut f);
        assert_eq!(lines(&out), ["three"]);
        assert!(
            matches!(&out[0], FollowItem::Changed(m) if m.contains("already read")),
            "{out:?}"
        );
        assert!(!out.contains(&FollowItem::Restarted));
        // The next save of the same content is followed without a report.
        std::fs::write(&tmp, "one\ntwo\nthree\nfour\n").unwrap();
        std::fs::rename(&tmp, &p).unwrap();
        assert_eq!(
            poll(&mut f),
            [FollowItem::Line {
                number: 4,
                text: "four".into()
            }]
        );
    }

    #[test]
    fn truncation_and_other_content_restart_from_the_start() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.txt");
        append(&p, "one\ntwo\n");
        let mut f = Follower::new(&p, false, 1000).unwrap();
        poll(&mut f);
        std::fs::OpenOptions::new()
            .write(true)
            .open(&p)
            .unwrap()
            .set_len(0)
            .unwrap();
        append(&p, "x\n");
        let out = poll(&mut f);
        assert!(
            matches!(&out[0], FollowItem::Changed(m) if m.contains("truncated")),
            "{out:?}"
        );
        assert_eq!(out[1], FollowItem::Restarted);
        assert_eq!(
            out[2],
            FollowItem::Line {
                number: 1,
                text: "x".into()
            }
        );
        // Rewritten in place, same length, different bytes.
        std::fs::write(&p, "y\n").unwrap();
        let out = poll(&mut f);
        assert!(
            matches!(&out[0], FollowItem::Changed(m) if m.contains("rewritten")),
            "{out:?}"
        );
        assert_eq!(lines(&out), ["y"]);
    }

    #[test]
    fn an_overlong_line_is_cut_and_the_next_line_read() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.txt");
        append(&p, &format!("{}\nok\n", "z".repeat(50)));
        let mut f = Follower::new(&p, false, 10).unwrap();
        let out = poll(&mut f);
        assert!(
            matches!(&out[0], FollowItem::TooLong { number: 1, len, .. } if *len == 50),
            "{out:?}"
        );
        assert_eq!(
            out[1],
            FollowItem::Line {
                number: 2,
                text: "ok".into()
            }
        );
    }

    #[test]
    fn a_file_that_disappears_is_reported_once_and_waited_for() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.txt");
        append(&p, "one\n");
        let mut f = Follower::new(&p, false, 1000).unwrap();
        poll(&mut f);
        std::fs::remove_file(&p).unwrap();
        let out = poll(&mut f);
        assert!(matches!(&out[..], [FollowItem::Changed(m)] if m.contains("disappeared")));
        assert!(poll(&mut f).is_empty());
        append(&p, "one\ntwo\n");
        assert_eq!(lines(&poll(&mut f)), ["two"]);
    }
}
