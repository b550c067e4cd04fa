//! Receive-side accounting of a cyclic link by sequence number: every datagram is new,
//! duplicated or reordered (arrived after a newer one), and the gaps left at the end are lost.
//! A window of [`WINDOW`] sequence numbers is remembered; older ones count as reordered. No
//! allocation. A sequence number older than the window is [`SeqClass::Stale`] (a replay or a
//! frame so late it is useless); one further ahead of the newest than [`MAX_SEQ_JUMP`] is
//! [`SeqClass::Jump`] and is not remembered (it would poison the window: every later frame
//! would look old).

/// Sequence numbers remembered behind the newest.
pub const WINDOW: u64 = 1024;
/// The largest step ahead of the newest sequence number accepted (17 min of frames at 1 kHz).
pub const MAX_SEQ_JUMP: u64 = 1 << 20;

/// How a frame's sequence number relates to those seen before.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqClass {
    /// Newer than every frame before.
    New,
    /// Seen already.
    Duplicate,
    /// Older than a frame already received, not seen before.
    Reordered,
    /// Older than the window: a replay, or useless.
    Stale,
    /// More than [`MAX_SEQ_JUMP`] ahead of the newest: rejected, not remembered.
    Jump,
}

/// The sequence-number window of one direction of a link.
#[derive(Debug, Clone)]
pub struct SeqWindow {
    max: Option<u64>,
    bits: [u64; (WINDOW / 64) as usize],
    unique: u64,
}

impl Default for SeqWindow {
    fn default() -> Self {
        SeqWindow {
            max: None,
            bits: [0; (WINDOW / 64) as usize],
            unique: 0,
        }
    }
}

impl SeqWindow {
    fn bit(&mut self, s: u64) -> (&mut u64, u64) {
        let i = (s % WINDOW) as usize;
        (&mut self.bits[i / 64], 1u64 << (i % 64))
    }

    /// Classifies `seq` and remembers it.
    pub fn observe(&mut self, seq: u64) -> SeqClass {
        match self.max {
            Some(m) if seq <= m => {
                if m - seq >= WINDOW {
                    return SeqClass::Stale;
                }
                let (w, b) = self.bit(seq);
                if *w & b != 0 {
                    SeqClass::Duplicate
                } else {
                    *w |= b;
                    self.unique += 1;
                    if seq == m {
                        SeqClass::New
                    } else {
                        SeqClass::Reordered
                    }
                }
            }
            Some(m) if seq - m > MAX_SEQ_JUMP => SeqClass::Jump,
            prev => {
                // Forget what the window's new positions held.
                let from = prev.map_or(0, |m| m + 1);
                if seq - from >= WINDOW {
                    self.bits = [0; (WINDOW / 64) as usize];
                } else {
                    for s in from..=seq {
                        let (w, b) = self.bit(s);
                        *w &= !b;
                    }
                }
                let (w, b) = self.bit(seq);
                *w |= b;
                self.max = Some(seq);
                self.unique += 1;
                SeqClass::New
            }
        }
    }

    /// Sequence numbers from 0 to the newest never received.
    pub fn gaps(&self) -> u64 {
        self.max.map_or(0, |m| (m + 1).saturating_sub(self.unique))
    }

    pub fn newest(&self) -> Option<u64> {
        self.max
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classifies() {
        let mut w = SeqWindow::default();
        assert_eq!(w.observe(0), SeqClass::New);
        assert_eq!(w.observe(2), SeqClass::New);
        assert_eq!(w.observe(2), SeqClass::Duplicate);
        assert_eq!(w.gaps(), 1);
        assert_eq!(w.observe(1), SeqClass::Reordered);
        assert_eq!(w.observe(1), SeqClass::Duplicate);
        assert_eq!(w.gaps(), 0);
        assert_eq!(w.observe(5000), SeqClass::New);
        assert_eq!(w.gaps(), 5001 - 4);
        assert_eq!(w.observe(10), SeqClass::Stale);
        assert_eq!(w.observe(5000 + MAX_SEQ_JUMP + 1), SeqClass::Jump);
        assert_eq!(w.newest(), Some(5000));
        assert_eq!(w.observe(1 << 63), SeqClass::Jump);
        assert_eq!(w.observe(5001), SeqClass::New);
    }

    #[test]
    fn a_first_frame_far_out_cannot_poison_the_window() {
        // The first frame of a session starts the window wherever it is; after that no frame
        // can move it further than MAX_SEQ_JUMP.
        let mut w = SeqWindow::default();
        assert_eq!(w.observe(0), SeqClass::New);
        assert_eq!(w.observe(u64::MAX), SeqClass::Jump);
        assert_eq!(w.observe(1), SeqClass::New);
    }
}
