//! A file writer that hands the kernel at most a page per `write(2)`.
//!
//! Why: on a kernel without preemption (`preempt=none`, this project's VM) a thread inside a
//! system call keeps its CPU until the call returns, whatever its priority; a SCHED_FIFO loop
//! thread woken meanwhile waits. The MCAP part writers beside the loop write a compressed
//! chunk (tens to hundreds of KiB) in one call, and at 10 kHz a third of the late ticks of a
//! traced run (2026-12-25) began while a writer thread ran on a loop CPU. One page per call
//! bounds each such section to a page copy; the return to user space between calls is where
//! the loop thread gets the CPU.
//!
//! Not for: the cyclic path (it writes nothing).

use std::io::{self, Seek, SeekFrom, Write};

/// The most bytes one `write` passes on.
pub const MAX_WRITE: usize = 4096;

/// Passes every write on in pieces of at most [`MAX_WRITE`] bytes (a short write, which
/// `write_all` and `BufWriter` continue).
#[derive(Debug)]
pub struct PageWrites<W>(pub W);

impl<W: Write> Write for PageWrites<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.0.write(&buf[..buf.len().min(MAX_WRITE)])
    }

    fn flush(&mut self) -> io::Result<()> {
        self.0.flush()
    }
}

/// MCAP's writer seeks back to patch its header and chunk lengths.
impl<W: Seek> Seek for PageWrites<W> {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.0.seek(pos)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Records the size of every write it is given.
    #[derive(Debug)]
    struct Sizes(Vec<usize>, Vec<u8>);

    impl Write for Sizes {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            self.0.push(buf.len());
            self.1.extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_large_write_reaches_the_file_a_page_at_a_time_and_whole() {
        let data: Vec<u8> = (0..10_000u32).map(|i| (i % 251) as u8).collect();
        let mut w = io::BufWriter::new(PageWrites(Sizes(Vec::new(), Vec::new())));
        w.write_all(&data[..100]).unwrap();
        w.write_all(&data[100..]).unwrap();
        let inner = w.into_inner().unwrap().0;
        assert!(inner.0.iter().all(|&n| n <= MAX_WRITE), "{:?}", inner.0);
        assert!(inner.0.len() >= 3, "{:?}", inner.0);
        assert_eq!(inner.1, data);
    }
}
