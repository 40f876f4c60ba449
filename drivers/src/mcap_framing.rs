//! The record framing of an MCAP file, checked before the `mcap` crate reads it: every record
//! inside the file, and every record inside an uncompressed chunk inside its chunk. (mcap 0.26
//! subtracts an inner record's length from what is left of its chunk unchecked: a record that
//! overruns an uncompressed chunk overflows there.) Reads only record headers and seeks past
//! the rest.

use std::io::{Read, Seek, SeekFrom};

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
const CHUNK: u8 = 0x06;
const FOOTER: u8 = 0x02;

fn u64_at(b: &[u8]) -> u64 {
    u64::from_le_bytes(b[..8].try_into().expect("8 bytes"))
}

/// `Err(why)` when a record's length runs past the file or past its chunk.
pub(crate) fn check(mut r: impl Read + Seek, size: u64) -> Result<(), String> {
    let mut magic = [0u8; 8];
    if r.read_exact(&mut magic).is_err() || &magic != MAGIC {
        return Err("no MCAP magic at the start".into());
    }
    let mut at = 8u64;
    // The trailing magic follows the footer; a file cut short ends wherever it ends (the reader
    // says so itself).
    while at + 9 <= size {
        let mut head = [0u8; 9];
        r.read_exact(&mut head).map_err(|e| e.to_string())?;
        let (opcode, len) = (head[0], u64_at(&head[1..]));
        at += 9;
        if len > size - at {
            return Err(format!(
                "record 0x{opcode:02x} at byte {} claims {len} bytes, past the end of the file",
                at - 9
            ));
        }
        if opcode == CHUNK {
            check_chunk(&mut r, at, len)?;
        }
        if opcode == FOOTER {
            return Ok(());
        }
        at += len;
        r.seek(SeekFrom::Start(at)).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// A chunk record of `len` bytes starting at `at`: its records field inside it, and, when it
/// is not compressed, each inner record inside that.
fn check_chunk(r: &mut (impl Read + Seek), at: u64, len: u64) -> Result<(), String> {
    let bad = |what: &str| format!("chunk at byte {}: {what}", at - 9);
    // message_start_time, message_end_time, uncompressed_size, uncompressed_crc, compression.
    if len < 8 + 8 + 8 + 4 + 4 + 8 {
        return Err(bad("shorter than its header"));
    }
    let mut fixed = [0u8; 32];
    r.read_exact(&mut fixed).map_err(|e| e.to_string())?;
    let clen = u32::from_le_bytes(fixed[28..32].try_into().expect("4 bytes")) as u64;
    let header = 32 + clen + 8;
    if header > len {
        return Err(bad("its compression name runs past it"));
    }
    r.seek(SeekFrom::Current(clen as i64))
        .map_err(|e| e.to_string())?;
    let mut rl = [0u8; 8];
    r.read_exact(&mut rl).map_err(|e| e.to_string())?;
    let records = u64_at(&rl);
    if records > len - header {
        return Err(bad("its records run past it"));
    }
    if clen != 0 {
        return Ok(());
    }
    let mut left = records;
    while left > 0 {
        let mut head = [0u8; 9];
        if left < 9 {
            return Err(bad("a record header is cut by its end"));
        }
        r.read_exact(&mut head).map_err(|e| e.to_string())?;
        let inner = u64_at(&head[1..]);
        left -= 9;
        if inner > left {
            return Err(bad(&format!(
                "an inner record 0x{:02x} claims {inner} bytes, {left} are left",
                head[0]
            )));
        }
        left -= inner;
        r.seek(SeekFrom::Current(inner as i64))
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    fn record(op: u8, body: &[u8]) -> Vec<u8> {
        let mut v = vec![op];
        v.extend((body.len() as u64).to_le_bytes());
        v.extend(body);
        v
    }

    fn chunk(records: &[u8], compression: &str) -> Vec<u8> {
        let mut b = vec![0u8; 28];
        b.extend((compression.len() as u32).to_le_bytes());
        b.extend(compression.as_bytes());
        b.extend((records.len() as u64).to_le_bytes());
        b.extend(records);
        record(CHUNK, &b)
    }

    fn file(records: &[Vec<u8>]) -> Vec<u8> {
        let mut f = MAGIC.to_vec();
        records.iter().for_each(|r| f.extend(r));
        f
    }

    fn run(f: &[u8]) -> Result<(), String> {
        check(Cursor::new(f), f.len() as u64)
    }

    #[test]
    fn framing_inside_the_file_and_inside_chunks() {
        let inner = [record(0x05, b"msg"), record(0x05, b"more")].concat();
        assert_eq!(
            run(&file(&[record(0x01, b"hdr"), chunk(&inner, "")])),
            Ok(())
        );
        // Compressed chunks' contents are the decompressor's to check.
        assert_eq!(run(&file(&[chunk(b"\xff\xff", "zstd")])), Ok(()));
        // An inner record longer than what is left of its chunk.
        let mut over = record(0x05, b"msg");
        over[1] = 200;
        let e = run(&file(&[chunk(&over, "")])).unwrap_err();
        assert!(e.contains("inner record 0x05 claims 200"), "{e}");
        // A record past the end of the file; a chunk whose records field overruns it.
        let mut big = record(0x01, b"hdr");
        big[8] = 1;
        assert!(run(&file(&[big])).unwrap_err().contains("past the end"));
        let mut c = chunk(&inner, "");
        let at = 9 + 28 + 4;
        c[at..at + 8].copy_from_slice(&1000u64.to_le_bytes());
        assert!(run(&file(&[c])).unwrap_err().contains("records run past"));
        assert!(run(b"not an mcap").is_err());
    }
}
