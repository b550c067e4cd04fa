//! The machine a benchmark ran on, and pinning to one core.

use std::fs;

/// What a reader needs to compare figures across machines.
#[derive(Debug, Clone)]
pub struct Machine {
    /// CPU model (`model name` of /proc/cpuinfo, or the best the platform offers).
    pub cpu: String,
    /// Logical CPUs in /proc/cpuinfo (0 when unknown).
    pub logical_cpus: usize,
    /// CPUs this process may run on.
    pub available: usize,
    /// Kernel release (`uname -r`).
    pub kernel: String,
    /// The first line of /proc/version.
    pub version: String,
    /// The core the benchmark thread was pinned to.
    pub pinned: Option<usize>,
}

impl Machine {
    pub fn detect(pinned: Option<usize>) -> Machine {
        let cpuinfo = fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let field = |key: &str| {
            cpuinfo.lines().find_map(|l| {
                let (k, v) = l.split_once(':')?;
                (k.trim() == key).then(|| v.trim().to_string())
            })
        };
        let cpu = field("model name")
            .or_else(|| field("Hardware"))
            .or_else(|| field("CPU part").map(|p| format!("CPU part {p}")))
            .unwrap_or_else(|| std::env::consts::ARCH.to_string());
        let logical_cpus = cpuinfo
            .lines()
            .filter(|l| l.split(':').next().map(str::trim) == Some("processor"))
            .count();
        let available = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(0);
        let version = fs::read_to_string("/proc/version")
            .unwrap_or_default()
            .lines()
            .next()
            .unwrap_or("")
            .to_string();
        let kernel = fs::read_to_string("/proc/sys/kernel/osrelease")
            .map(|s| s.trim().to_string())
            .ok()
            .filter(|s| !s.is_empty())
            .or_else(|| version.split_whitespace().nth(2).map(String::from))
            .unwrap_or_else(|| "unknown".into());
        Machine {
            cpu,
            logical_cpus,
            available,
            kernel,
            version,
            pinned,
        }
    }

    /// One line for the report's header.
    pub fn describe(&self) -> String {
        let pin = match self.pinned {
            Some(c) => format!("pinned to core {c}"),
            None => "not pinned".into(),
        };
        format!(
            "{}, {} logical CPUs ({} available), Linux {}, {pin}",
            self.cpu, self.logical_cpus, self.available, self.kernel
        )
    }

    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "cpu": self.cpu,
            "logical_cpus": self.logical_cpus,
            "available_cpus": self.available,
            "kernel": self.kernel,
            "proc_version": self.version,
            "pinned_core": self.pinned,
        })
    }
}

/// Pins the calling thread to `core` (a core id as the OS numbers them).
pub fn pin(core: usize) -> Result<(), String> {
    let ids = core_affinity::get_core_ids().ok_or("cannot list the cores of this machine")?;
    let id = ids
        .into_iter()
        .find(|c| c.id == core)
        .ok_or_else(|| format!("no core {core} available to this process"))?;
    if core_affinity::set_for_current(id) {
        Ok(())
    } else {
        Err(format!("could not pin to core {core}"))
    }
}
