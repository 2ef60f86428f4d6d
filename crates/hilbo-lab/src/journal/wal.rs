//! What a journal's write-ahead log holds, read byte by byte before SQLite
//! opens the file (SQLite would silently drop a damaged tail, and its first
//! connection rebuilds the `-shm` index that tells how much the writer had
//! committed).
//!
//! # The format (SQLite, "Database File Format", section 4)
//!
//! The `-wal` file is a 32-byte header (magic `0x377f0682` or `0x377f0683`,
//! format version, page size, checkpoint sequence, two salts, a checksum of
//! the first 24 bytes) followed by frames, each a 24-byte header (page
//! number, database size in pages after a commit or 0, the two salts, a
//! checksum) and one page. The checksums are cumulative: with the 32-bit
//! words `x_0, x_1, ...` of the data (big-endian if the magic's low bit is
//! set, else little-endian) and the running pair `(s_0, s_1)`,
//!
//! ```text
//! s_0 += x_{2i} + s_1,   s_1 += x_{2i+1} + s_0        (mod 2^32)
//! ```
//!
//! starting from the header's checksum and running over the first 8 bytes of
//! each frame header and its page. SQLite's recovery keeps the frames while
//! the salts match the header and the chain holds, up to the last commit
//! frame (non-zero database size); everything after is ignored.
//!
//! # Telling damage from a torn tail
//!
//! Frames after the recovered end are normal after a kill: a transaction
//! whose commit frame was never written, or frames of an earlier generation
//! of the log (other salts). Two signs show instead that committed frames
//! were lost:
//!
//! 1. **Valid frames after the break.** A frame `j` after the break that
//!    carries the header's salts and whose checksum holds when the chain is
//!    started from the checksum stored in frame `j - 1` is a frame SQLite
//!    wrote in this generation: the break before it is damage (a flipped
//!    bit), not a torn end.
//! 2. **The index says more.** The `-shm` file left by a writer that did not
//!    close holds a header (two equal copies with their own checksum) with
//!    `mxFrame`, the last frame the writer had committed, and the salts of
//!    its log. If it is intact, its salts are the log's and `mxFrame`
//!    exceeds the recovered frames, the log was truncated or damaged.
//!
//! A log truncated and copied without its `-shm` cannot be told from a
//! shorter session by these means; `hilbo export --checkpoint` (and every
//! resume) folds the log into the database so that the `.sqlite` file alone
//! holds the session.
//!
//! # References
//! - SQLite, "Database File Format", 4. The Write-Ahead Log,
//!   <https://www.sqlite.org/fileformat2.html#walformat>.
//! - SQLite, "Write-Ahead Logging", <https://www.sqlite.org/wal.html>.

use std::path::Path;

const WAL_HEADER: usize = 32;
const FRAME_HEADER: usize = 24;
const SHM_HEADER: usize = 48;

/// What the write-ahead log of a journal holds.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct WalReport {
    /// Bytes in the `-wal` file (0: none).
    pub wal_bytes: u64,
    /// Frames SQLite's recovery keeps (up to the last valid commit frame).
    pub recovered_frames: u64,
    /// Complete frames in the file.
    pub frames_in_file: u64,
    /// What shows that committed data was lost, in words (empty: nothing).
    pub damage: Vec<String>,
}

fn word(b: &[u8], big_endian: bool) -> u32 {
    let a = [b[0], b[1], b[2], b[3]];
    if big_endian {
        u32::from_be_bytes(a)
    } else {
        u32::from_le_bytes(a)
    }
}

/// The cumulative checksum over `data` (a multiple of 8 bytes).
fn checksum(mut s: (u32, u32), data: &[u8], big_endian: bool) -> (u32, u32) {
    for pair in data.chunks_exact(8) {
        s.0 =
            s.0.wrapping_add(word(&pair[0..4], big_endian))
                .wrapping_add(s.1);
        s.1 =
            s.1.wrapping_add(word(&pair[4..8], big_endian))
                .wrapping_add(s.0);
    }
    s
}

fn be(b: &[u8]) -> u32 {
    u32::from_be_bytes([b[0], b[1], b[2], b[3]])
}

/// The `-shm` header if both copies are equal, initialised and check.
/// Returns (`mxFrame`, the salts as stored).
fn shm_header(shm: &[u8]) -> Option<(u32, [u8; 8])> {
    if shm.len() < 2 * SHM_HEADER || shm[..SHM_HEADER] != shm[SHM_HEADER..2 * SHM_HEADER] {
        return None;
    }
    let h = &shm[..SHM_HEADER];
    let version = u32::from_ne_bytes([h[0], h[1], h[2], h[3]]);
    if version != 3_007_000 || h[12] != 1 {
        return None;
    }
    // The index's own checksum is in native byte order.
    let native_big = cfg!(target_endian = "big");
    let sum = checksum((0, 0), &h[..40], native_big);
    let stored = (
        u32::from_ne_bytes([h[40], h[41], h[42], h[43]]),
        u32::from_ne_bytes([h[44], h[45], h[46], h[47]]),
    );
    if sum != stored {
        return None;
    }
    let mx_frame = u32::from_ne_bytes([h[16], h[17], h[18], h[19]]);
    let mut salts = [0u8; 8];
    salts.copy_from_slice(&h[32..40]);
    Some((mx_frame, salts))
}

fn sibling(path: &Path, suffix: &str) -> std::path::PathBuf {
    let mut name = path.as_os_str().to_os_string();
    name.push(suffix);
    name.into()
}

/// Inspect `path-wal` and `path-shm` (files that cannot be read count as
/// absent).
pub(crate) fn inspect(path: &Path) -> WalReport {
    let wal = std::fs::read(sibling(path, "-wal")).unwrap_or_default();
    let shm = std::fs::read(sibling(path, "-shm")).unwrap_or_default();
    inspect_bytes(&wal, &shm)
}

pub(crate) fn inspect_bytes(wal: &[u8], shm: &[u8]) -> WalReport {
    let mut report = WalReport {
        wal_bytes: wal.len() as u64,
        ..WalReport::default()
    };
    let index = shm_header(shm);
    if wal.len() < WAL_HEADER {
        if let Some((mx, _)) = index.filter(|(mx, _)| *mx > 0) {
            report.damage.push(format!(
                "the write-ahead log is missing or cut to {} bytes, but its index says the writer had committed {mx} frames",
                wal.len()
            ));
        }
        return report;
    }
    let magic = be(&wal[0..4]);
    let page_size = be(&wal[8..12]) as usize;
    let page_ok = (512..=65536).contains(&page_size) && page_size.is_power_of_two();
    if (magic & !1) != 0x377f_0682 || !page_ok {
        report.damage.push(format!(
            "the write-ahead log's header is not one SQLite writes (magic {magic:#010x}, page size {page_size})"
        ));
        return report;
    }
    let big = magic & 1 == 1;
    let frame = FRAME_HEADER + page_size;
    report.frames_in_file = ((wal.len() - WAL_HEADER) / frame) as u64;
    let header_sum = checksum((0, 0), &wal[..24], big);
    if header_sum != (be(&wal[24..28]), be(&wal[28..32])) {
        if report.frames_in_file > 0 {
            report.damage.push(format!(
                "the write-ahead log's header fails its checksum: SQLite ignores all {} frames of the log",
                report.frames_in_file
            ));
        }
        return report;
    }
    let salts = &wal[16..24];
    let frame_at = |i: usize| &wal[WAL_HEADER + i * frame..WAL_HEADER + (i + 1) * frame];
    let stored = |f: &[u8]| (be(&f[16..20]), be(&f[20..24]));
    let step = |s: (u32, u32), f: &[u8]| {
        let s = checksum(s, &f[..8], big);
        checksum(s, &f[FRAME_HEADER..], big)
    };
    let n = report.frames_in_file as usize;
    let mut s = header_sum;
    let mut valid = 0usize;
    for i in 0..n {
        let f = frame_at(i);
        if &f[8..16] != salts {
            break;
        }
        s = step(s, f);
        if s != stored(f) {
            break;
        }
        valid = i + 1;
        if be(&f[4..8]) != 0 {
            report.recovered_frames = valid as u64;
        }
    }
    // Sign 1: a frame of this generation after the break.
    let later = (valid + 1..n).find(|&j| {
        let f = frame_at(j);
        &f[8..16] == salts && step(stored(frame_at(j - 1)), f) == stored(f)
    });
    if let Some(j) = later {
        report.damage.push(format!(
            "frame {} of the write-ahead log is damaged: SQLite stops there, yet frame {} after it is intact (a flipped bit, not a torn end)",
            valid + 1,
            j + 1
        ));
    }
    // Sign 2: the writer's index says more was committed.
    if let Some((mx, shm_salts)) = index {
        if shm_salts == salts && u64::from(mx) > report.recovered_frames {
            report.damage.push(format!(
                "the writer had committed {mx} frames of the write-ahead log, only {} can be read (the log was truncated or damaged)",
                report.recovered_frames
            ));
        }
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A log of `commits` one-frame commits with page size 512.
    fn log(commits: usize) -> Vec<u8> {
        let page = 512usize;
        let mut w = Vec::new();
        w.extend(0x377f_0682u32.to_be_bytes());
        w.extend(3_007_000u32.to_be_bytes());
        w.extend((page as u32).to_be_bytes());
        w.extend(0u32.to_be_bytes());
        w.extend(0x1111_2222u32.to_be_bytes());
        w.extend(0x3333_4444u32.to_be_bytes());
        let mut s = checksum((0, 0), &w[..24], false);
        w.extend(s.0.to_be_bytes());
        w.extend(s.1.to_be_bytes());
        for i in 0..commits {
            let mut f = Vec::new();
            f.extend((i as u32 + 1).to_be_bytes());
            f.extend((i as u32 + 1).to_be_bytes());
            f.extend(&w[16..24].to_vec());
            let data: Vec<u8> = (0..page).map(|k| (k * 7 + i) as u8).collect();
            s = checksum(s, &f[..8], false);
            s = checksum(s, &data, false);
            f.extend(s.0.to_be_bytes());
            f.extend(s.1.to_be_bytes());
            f.extend(data);
            w.extend(f);
        }
        w
    }

    fn shm_for(wal: &[u8], mx: u32) -> Vec<u8> {
        let mut h = vec![0u8; SHM_HEADER];
        h[0..4].copy_from_slice(&3_007_000u32.to_ne_bytes());
        h[12] = 1;
        h[16..20].copy_from_slice(&mx.to_ne_bytes());
        h[32..40].copy_from_slice(&wal[16..24]);
        let s = checksum((0, 0), &h[..40], cfg!(target_endian = "big"));
        h[40..44].copy_from_slice(&s.0.to_ne_bytes());
        h[44..48].copy_from_slice(&s.1.to_ne_bytes());
        let mut shm = h.clone();
        shm.extend(h);
        shm.resize(32768, 0);
        shm
    }

    #[test]
    fn an_intact_log_is_recovered_whole() {
        let w = log(5);
        let r = inspect_bytes(&w, &shm_for(&w, 5));
        assert_eq!(r.recovered_frames, 5);
        assert_eq!(r.frames_in_file, 5);
        assert!(r.damage.is_empty(), "{:?}", r.damage);
        assert!(inspect_bytes(&[], &[]).damage.is_empty());
    }

    #[test]
    fn a_torn_tail_is_not_damage() {
        let w = log(5);
        // Half of a sixth frame, as a kill between its writes leaves it.
        let mut torn = w.clone();
        torn.extend(vec![9u8; 300]);
        let r = inspect_bytes(&torn, &shm_for(&w, 5));
        assert_eq!(r.recovered_frames, 5);
        assert!(r.damage.is_empty(), "{:?}", r.damage);
        // A garbage sixth frame (an uncommitted write): no later frame holds.
        let mut junk = w.clone();
        junk.extend(vec![3u8; 24 + 512]);
        assert!(inspect_bytes(&junk, &[]).damage.is_empty());
    }

    #[test]
    fn a_flipped_bit_is_damage() {
        let mut w = log(6);
        let third_page = 32 + 2 * (24 + 512) + 24 + 100;
        w[third_page] ^= 0x10;
        let r = inspect_bytes(&w, &[]);
        assert_eq!(r.recovered_frames, 2, "SQLite keeps the frames before it");
        assert_eq!(r.damage.len(), 1, "{:?}", r.damage);
        assert!(r.damage[0].contains("frame 3"), "{:?}", r.damage);
        // A flip in the last frame shows only through the index.
        let mut w = log(6);
        let last_page = 32 + 5 * (24 + 512) + 24 + 7;
        w[last_page] ^= 1;
        assert!(inspect_bytes(&w, &[]).damage.is_empty());
        let r = inspect_bytes(&w, &shm_for(&log(6), 6));
        assert_eq!(r.recovered_frames, 5);
        assert_eq!(r.damage.len(), 1, "{:?}", r.damage);
    }

    #[test]
    fn truncation_shows_through_the_index() {
        let w = log(8);
        let shm = shm_for(&w, 8);
        let cut = &w[..32 + 3 * (24 + 512) + 40];
        let r = inspect_bytes(cut, &shm);
        assert_eq!(r.recovered_frames, 3);
        assert!(r.damage[0].contains("committed 8 frames"), "{:?}", r.damage);
        // Without the index, a clean cut looks like a shorter log.
        assert!(inspect_bytes(cut, &[]).damage.is_empty());
        // An index of another generation (other salts) says nothing.
        let mut other = w.clone();
        other[16] ^= 1;
        assert!(inspect_bytes(cut, &shm_for(&other, 8)).damage.is_empty());
        // A damaged index says nothing either.
        let mut bad = shm.clone();
        bad[16] ^= 1;
        assert!(inspect_bytes(cut, &bad).damage.is_empty());
        // The log gone entirely.
        let r = inspect_bytes(&[], &shm);
        assert_eq!(r.damage.len(), 1);
    }

    #[test]
    fn a_damaged_header_is_damage() {
        let mut w = log(3);
        w[13] ^= 4;
        let r = inspect_bytes(&w, &[]);
        assert_eq!(r.recovered_frames, 0);
        assert!(r.damage[0].contains("header"), "{:?}", r.damage);
    }
}
