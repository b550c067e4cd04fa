//! What makes the drive link a session rather than a port: the shared key (read from a file
//! that only its owner may read), random nonces for the handshake, and the counters of what
//! each side drops, per reason. See docs/drive.md, "Sessions and authentication".
//!
//! Key file: 64 hexadecimal digits (32 bytes), an optional trailing newline, nothing else; a
//! regular file owned by the user running the process, with no group or other permission bits
//! (mode 0600 or 0400). Anything else is refused with the reason.

use std::io::Write;
use std::os::unix::fs::{MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::frame::{Auth, KEY_LEN};

/// Datagrams a side dropped, by the first check they failed. None of them is ever answered and
/// no field of them is used.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Drops {
    /// From an address other than the session's peer (the runtime: other than the drive's
    /// configured address; the drive: other than the session master's, while a session is
    /// open). Not parsed further.
    pub foreign_source: u64,
    /// Wrong length, magic, version (e.g. a version 1 frame), kind or reserved bytes.
    pub malformed: u64,
    /// Well formed, but the MAC (plaintext mode: the CRC) does not match, or the frame is
    /// plaintext on an authenticated link (or the reverse).
    pub unauthenticated: u64,
    /// Authentic, but of another session (a replay from an earlier run, a setpoint before any
    /// handshake, a second master's hello while a session is open).
    pub wrong_session: u64,
    /// A sequence number older than the replay window.
    pub replayed: u64,
    /// A sequence number too far ahead of the newest (`link::MAX_SEQ_JUMP`).
    pub seq_jump: u64,
    /// A tick further from this side's than the configured bound (`max_tick_jump`): never
    /// integrated, its controlword never evaluated.
    pub tick_jump: u64,
    /// A frame kind this side never receives (e.g. a setpoint at the runtime).
    pub wrong_kind: u64,
}

impl Drops {
    /// All datagrams dropped.
    pub fn total(&self) -> u64 {
        self.foreign_source
            + self.malformed
            + self.unauthenticated
            + self.wrong_session
            + self.replayed
            + self.seq_jump
            + self.tick_jump
            + self.wrong_kind
    }
}

/// Why a key file was refused.
#[derive(Debug)]
pub enum KeyError {
    Io(PathBuf, std::io::Error),
    NotAFile(PathBuf),
    NotOwner { path: PathBuf, owner: u32, uid: u32 },
    Permissions { path: PathBuf, mode: u32 },
    Format(PathBuf, String),
}

impl std::fmt::Display for KeyError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            KeyError::Io(p, e) => write!(f, "drive key {}: {e}", p.display()),
            KeyError::NotAFile(p) => write!(f, "drive key {}: not a regular file", p.display()),
            KeyError::NotOwner { path, owner, uid } => write!(
                f,
                "drive key {}: owned by uid {owner}, not by this user (uid {uid})",
                path.display()
            ),
            KeyError::Permissions { path, mode } => write!(
                f,
                "drive key {}: mode {mode:04o} lets other users read or change it; \
                 it must be user-only: `chmod 600 {}`",
                path.display(),
                path.display()
            ),
            KeyError::Format(p, why) => write!(
                f,
                "drive key {}: {why}; expected 64 hexadecimal digits (create one with \
                 `hil drive-key <file>`)",
                p.display()
            ),
        }
    }
}

impl std::error::Error for KeyError {}

/// Reads a key file, refusing one that is not user-only.
pub fn load_key(path: &Path) -> Result<[u8; KEY_LEN], KeyError> {
    let io = |e| KeyError::Io(path.to_path_buf(), e);
    // Not following a symlink to somewhere else: the checks are about this file.
    let meta = std::fs::symlink_metadata(path).map_err(io)?;
    if !meta.file_type().is_file() {
        return Err(KeyError::NotAFile(path.to_path_buf()));
    }
    // SAFETY: geteuid has no preconditions.
    let uid = unsafe { libc::geteuid() };
    if meta.uid() != uid {
        return Err(KeyError::NotOwner {
            path: path.to_path_buf(),
            owner: meta.uid(),
            uid,
        });
    }
    let mode = meta.permissions().mode() & 0o7777;
    if mode & 0o077 != 0 {
        return Err(KeyError::Permissions {
            path: path.to_path_buf(),
            mode,
        });
    }
    if meta.len() > 4096 {
        return Err(KeyError::Format(path.to_path_buf(), "file too long".into()));
    }
    let text = std::fs::read_to_string(path).map_err(io)?;
    parse_key(text.strip_suffix('\n').unwrap_or(&text))
        .map_err(|why| KeyError::Format(path.to_path_buf(), why))
}

/// 64 hex digits to 32 bytes.
pub fn parse_key(hex: &str) -> Result<[u8; KEY_LEN], String> {
    let b = hex.as_bytes();
    if b.len() != 2 * KEY_LEN {
        return Err(format!("{} characters", b.len()));
    }
    let digit = |c: u8| -> Result<u8, String> {
        (c as char)
            .to_digit(16)
            .map(|d| d as u8)
            .ok_or_else(|| format!("`{}` is not a hexadecimal digit", c as char))
    };
    let mut key = [0u8; KEY_LEN];
    for (i, k) in key.iter_mut().enumerate() {
        *k = digit(b[2 * i])? << 4 | digit(b[2 * i + 1])?;
    }
    Ok(key)
}

/// Creates a new key file at `path` (mode 0600, refusing to overwrite) with a random key.
pub fn write_key(path: &Path) -> std::io::Result<[u8; KEY_LEN]> {
    let mut key = [0u8; KEY_LEN];
    random_bytes(&mut key)?;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)?;
    // The umask cannot widen 0600, but a pre-set umask could narrow it: set it explicitly.
    f.set_permissions(std::fs::Permissions::from_mode(0o600))?;
    let mut hex = String::with_capacity(2 * KEY_LEN + 1);
    for b in key {
        hex.push_str(&format!("{b:02x}"));
    }
    hex.push('\n');
    f.write_all(hex.as_bytes())?;
    f.sync_all()?;
    Ok(key)
}

/// The link's authentication: the key file's MAC, or the lab-only plaintext mode.
pub fn auth(key_file: Option<&Path>, plaintext: bool) -> Result<Auth, String> {
    match (key_file, plaintext) {
        (_, true) => Ok(Auth::Plaintext),
        (Some(p), false) => load_key(p)
            .map(|k| Auth::mac(&k))
            .map_err(|e| e.to_string()),
        (None, false) => Err(
            "the drive link needs a key file (`[runtime.drive] key_file`), or `plaintext = true` \
             on both sides for a lab link"
                .into(),
        ),
    }
}

/// The line both sides print at start in plaintext mode.
pub const PLAINTEXT_WARNING: &str = "WARNING: drive link in PLAINTEXT mode (lab only): frames \
     carry a CRC, no MAC; anyone who can reach the port can command the drive";

/// Bytes from the kernel's CSPRNG (getrandom(2)).
pub fn random_bytes(buf: &mut [u8]) -> std::io::Result<()> {
    let mut done = 0;
    while done < buf.len() {
        // SAFETY: writes at most `len - done` bytes into the rest of `buf`.
        let n = unsafe { libc::getrandom(buf[done..].as_mut_ptr().cast(), buf.len() - done, 0) };
        if n < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return Err(e);
        }
        done += n as usize;
    }
    Ok(())
}

/// A random, non-zero 64-bit nonce.
pub fn nonce() -> std::io::Result<u64> {
    loop {
        let mut b = [0u8; 8];
        random_bytes(&mut b)?;
        let n = u64::from_le_bytes(b);
        if n != 0 {
            return Ok(n);
        }
    }
}

/// The session id both nonces make (never 0: 0 means "no session").
pub fn session_id(master_nonce: u64, drive_nonce: u64) -> u64 {
    let id = master_nonce ^ drive_nonce.rotate_left(29);
    if id == 0 {
        1
    } else {
        id
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_hex_keys() {
        let k = parse_key(&"0f".repeat(32)).unwrap();
        assert_eq!(k, [0x0f; 32]);
        assert!(parse_key(&"0f".repeat(31)).is_err());
        assert!(parse_key(&format!("{}zz", "0f".repeat(31))).is_err());
    }

    #[test]
    fn nonces_differ() {
        assert_ne!(nonce().unwrap(), nonce().unwrap());
    }
}
