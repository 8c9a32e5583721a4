//! The byte-level core: positioned reads from the shard file, so that the indexed path reads
//! only the footer, the summary and the chunks it needs, without a seek position to share.

use std::fs::File;

/// Fills `buf` with the bytes of `file` starting at `offset`.
pub(super) fn read_at(file: &File, offset: u64, buf: &mut [u8]) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileExt;
        file.read_exact_at(buf, offset)
    }
    #[cfg(windows)]
    {
        use std::os::windows::fs::FileExt;
        let mut done = 0;
        while done < buf.len() {
            let n = file.seek_read(&mut buf[done..], offset + done as u64)?;
            if n == 0 {
                return Err(std::io::ErrorKind::UnexpectedEof.into());
            }
            done += n;
        }
        Ok(())
    }
}

/// `len` bytes of `file` from `offset`, in a new buffer.
pub(super) fn read_vec(file: &File, offset: u64, len: u64) -> std::io::Result<Vec<u8>> {
    let len = usize::try_from(len).map_err(|_| std::io::Error::other("length overflows"))?;
    let mut v = vec![0u8; len];
    read_at(file, offset, &mut v)?;
    Ok(v)
}
