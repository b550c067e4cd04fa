//! Two network namespaces joined by a veth pair (as root, with `ip netns`), for the tests
//! that put a drive emulator on the far side of a real link.

use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};

/// Two network namespaces joined by a veth pair, removed on drop.
pub struct Netns {
    pub a: String,
    pub b: String,
    pub subnet: u32,
    /// The veth ends: `va` in `a`, `vb` in `b`.
    pub va: String,
    pub vb: String,
}

pub fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

impl Netns {
    /// A fresh pair (each call gets its own names, so tests of one binary may run at once).
    pub fn create() -> Result<Netns, String> {
        static N: AtomicU32 = AtomicU32::new(0);
        if unsafe { libc::geteuid() } != 0 {
            return Err("not root".into());
        }
        let pid = std::process::id();
        let i = N.fetch_add(1, Ordering::Relaxed);
        let n = Netns {
            a: format!("hilt-a-{pid}-{i}"),
            b: format!("hilt-b-{pid}-{i}"),
            subnet: (pid + 37 * i) % 250 + 1,
            va: format!("hva{pid}x{i}"),
            vb: format!("hvb{pid}x{i}"),
        };
        ip(&["netns", "add", &n.a])?;
        ip(&["netns", "add", &n.b])?;
        let (va, vb) = (n.va.clone(), n.vb.clone());
        ip(&[
            "-n", &n.a, "link", "add", &va, "type", "veth", "peer", "name", &vb, "netns", &n.b,
        ])?;
        ip(&[
            "-n",
            &n.a,
            "addr",
            "add",
            &format!("10.77.{}.1/24", n.subnet),
            "dev",
            &va,
        ])?;
        ip(&[
            "-n",
            &n.b,
            "addr",
            "add",
            &format!("10.77.{}.2/24", n.subnet),
            "dev",
            &vb,
        ])?;
        for (ns, dev) in [(&n.a, &va), (&n.b, &vb)] {
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(n)
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        // Deleting a namespace deletes its end of the veth pair, and with it the pair.
        let _ = ip(&["netns", "delete", &self.a]);
        let _ = ip(&["netns", "delete", &self.b]);
    }
}
