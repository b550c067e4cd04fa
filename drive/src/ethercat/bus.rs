//! The bus driver: a minimal `block_on` that runs one ethercrab future to completion on the
//! calling thread, sending the frames it queues on our [`RawSocket`] and feeding the replies
//! back into ethercrab, with a deadline.
//!
//! Why not ethercrab's own tx/rx task: that task runs on another thread (or executor), so each
//! cyclic exchange would cost two extra thread wake-ups (the cycle wakes the task to send, the
//! task wakes the cycle on the reply). Here the plant's cyclic thread itself sends, polls the
//! socket and completes the future: the cycle is `send → ppoll → recv → parse`, nothing else.
//! The futures are polled with a no-op waker; ethercrab's internal timers (async-io `Timer`s)
//! are honoured by re-polling at least every [`REPOLL_NS`], and our deadline bounds every wait.
//!
//! One upstream cost remains on this path: every ethercrab PDU future arms an async-io timer
//! for its response timeout when first polled, which pushes onto async-io's preallocated timer
//! queue and writes the reactor's eventfd (one syscall; async-io's own thread then wakes). It
//! allocates nothing on this thread (tested: `drive/tests/ethercat_lockstep.rs`).

use std::future::Future;
use std::pin::pin;
use std::task::{Context, Poll, Waker};

use ethercrab::{PduRx, PduTx, ReceiveAction};
use runtime::clock::monotonic_ns;

use super::socket::RawSocket;

/// Re-poll a pending future at least this often (ethercrab's wait loops use timers).
pub const REPOLL_NS: u64 = 1_000_000;
/// Largest Ethernet frame we receive (1514 + VLAN tag, rounded up).
const FRAME_BUF: usize = 1536;

/// The socket and ethercrab's two ends of its frame storage.
pub struct Bus {
    sock: RawSocket,
    tx: PduTx<'static>,
    rx: PduRx<'static>,
    buf: [u8; FRAME_BUF],
    /// CLOCK_MONOTONIC of the last frame sent / of the last reply ethercrab accepted.
    pub last_sent_ns: u64,
    pub last_reply_ns: u64,
    /// Frames received that ethercrab could not match or parse (a corrupted header, a reply
    /// to a frame already given up).
    pub rejected: u64,
    /// Frames received that were not EtherCAT replies (other traffic, our own broadcast).
    pub ignored: u64,
}

impl Bus {
    pub fn new(sock: RawSocket, tx: PduTx<'static>, rx: PduRx<'static>) -> Bus {
        Bus {
            sock,
            tx,
            rx,
            buf: [0; FRAME_BUF],
            last_sent_ns: 0,
            last_reply_ns: 0,
            rejected: 0,
            ignored: 0,
        }
    }

    /// Runs `fut` until it completes (`Some`) or `deadline_ns` passes (`None`: the future is
    /// dropped, which releases its frame in ethercrab's storage). Socket errors end the run.
    pub fn run<F: Future>(
        &mut self,
        fut: F,
        deadline_ns: u64,
    ) -> std::io::Result<Option<F::Output>> {
        let mut fut = pin!(fut);
        let mut cx = Context::from_waker(Waker::noop());
        loop {
            if let Poll::Ready(v) = fut.as_mut().poll(&mut cx) {
                return Ok(Some(v));
            }
            let mut send_error = None;
            while let Some(frame) = self.tx.next_sendable_frame() {
                let sock = &self.sock;
                let sent = frame.send_blocking(|data| {
                    sock.send(data).map_err(|e| {
                        send_error = Some(e);
                        ethercrab::error::Error::SendFrame
                    })
                });
                if sent.is_ok() {
                    self.last_sent_ns = monotonic_ns();
                }
            }
            if let Some(e) = send_error {
                return Err(e);
            }
            let now = monotonic_ns();
            if now >= deadline_ns {
                return Ok(None);
            }
            let wait = (deadline_ns - now).min(REPOLL_NS);
            if let Some(n) = self.sock.recv(&mut self.buf, wait)? {
                if n > self.buf.len() {
                    // Longer than any EtherCAT frame: not ours to parse.
                    self.rejected += 1;
                    continue;
                }
                let t = monotonic_ns();
                match self.rx.receive_frame(&self.buf[..n]) {
                    Ok(ReceiveAction::Processed) => self.last_reply_ns = t,
                    Ok(ReceiveAction::Ignored) => self.ignored += 1,
                    Err(_) => self.rejected += 1,
                }
            }
        }
    }
}
