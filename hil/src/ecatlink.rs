//! The EtherCAT drive link as the scenario configures it: the checks of the ethercat keys of
//! `[runtime.drive]` and the plant process's settings (`EthercatDrive`). docs/ethercat.md.

use drive::ethercat::pdo::Objects;
use drive::ethercat::{EthercatSettings, EMULATOR_PRODUCT_CODE, EMULATOR_VENDOR_ID};
use protocol::timing::{Mode, Timing};

use crate::runconfig::{Backend, EthercatKeys, RawDrive, ETHERCAT_MAX_WATCHDOG_MS};
use crate::scenario::Scenario;
use plant_emulator::PlantFile;

type KeyError = (&'static str, String);

/// A Linux interface name: 1 to 15 bytes, no `/`, whitespace or `:`, not `.` or `..`.
fn interface_name(key: &'static str, v: &str) -> Result<String, KeyError> {
    let ok = (1..=15).contains(&v.len())
        && v != "."
        && v != ".."
        && !v
            .bytes()
            .any(|b| b == b'/' || b == b':' || b.is_ascii_whitespace() || b == 0);
    if ok {
        Ok(v.to_string())
    } else {
        Err((
            key,
            format!(
                "`{v}` is not a network interface name (1 to 15 characters, no `/`, `:` or spaces)"
            ),
        ))
    }
}

/// The ethercat keys of `[runtime.drive]`, checked; `None` for another backend (which must
/// not set them).
pub(crate) fn resolve_ethercat(
    raw: &RawDrive,
    backend: Backend,
) -> Result<Option<EthercatKeys>, KeyError> {
    let ecat_only: [(&'static str, bool); 8] = [
        ("runtime.drive.interface", raw.interface.is_some()),
        ("runtime.drive.position", raw.position.is_some()),
        (
            "runtime.drive.emulator_interface",
            raw.emulator_interface.is_some(),
        ),
        ("runtime.drive.objects", raw.objects.is_some()),
        ("runtime.drive.vendor_id", raw.vendor_id.is_some()),
        ("runtime.drive.product_code", raw.product_code.is_some()),
        ("runtime.drive.counts_per_rev", raw.counts_per_rev.is_some()),
        (
            "runtime.drive.load_counts_per_rev",
            raw.load_counts_per_rev.is_some(),
        ),
    ];
    if backend != Backend::Ethercat {
        if let Some((key, _)) = ecat_only.iter().find(|(_, set)| *set) {
            return Err((key, "only for backend = \"ethercat\"".into()));
        }
        return Ok(None);
    }
    let udp_only: [(&'static str, bool); 5] = [
        ("runtime.drive.address", raw.address.is_some()),
        ("runtime.drive.local", raw.local.is_some()),
        ("runtime.drive.key_file", raw.key_file.is_some()),
        ("runtime.drive.plaintext", raw.plaintext),
        ("runtime.drive.max_tick_jump", raw.max_tick_jump.is_some()),
    ];
    if let Some((key, _)) = udp_only.iter().find(|(_, set)| *set) {
        return Err((
            key,
            "only for backend = \"udp\" (an EtherCAT segment has no address, session or key: \
             give it its own network interface)"
                .into(),
        ));
    }
    let interface = match &raw.interface {
        Some(i) => interface_name("runtime.drive.interface", i)?,
        None => {
            return Err((
                "runtime.drive.backend",
                "the ethercat backend needs `interface = \"...\"` (the EtherCAT segment's \
                 network interface)"
                    .into(),
            ))
        }
    };
    if let Some(ms) = raw.watchdog_ms {
        if ms > ETHERCAT_MAX_WATCHDOG_MS {
            return Err((
                "runtime.drive.watchdog_ms",
                format!(
                    "an EtherCAT sync-manager watchdog holds at most {ETHERCAT_MAX_WATCHDOG_MS} \
                     ms (65535 x 100 µs), got {ms}"
                ),
            ));
        }
    }
    let objects = match raw.objects.as_deref() {
        None | Some("exact") => Objects::Exact,
        Some("integer") => Objects::Integer,
        Some(other) => {
            return Err((
                "runtime.drive.objects",
                format!("unknown object set `{other}`; expected \"exact\" or \"integer\""),
            ))
        }
    };
    for (key, v) in [
        ("runtime.drive.counts_per_rev", raw.counts_per_rev),
        ("runtime.drive.load_counts_per_rev", raw.load_counts_per_rev),
    ] {
        if let Some(v) = v {
            if objects != Objects::Integer {
                return Err((key, "only with objects = \"integer\"".into()));
            }
            if !(v.is_finite() && v >= 1.0) {
                return Err((
                    key,
                    format!("increments per revolution, at least 1, got {v}"),
                ));
            }
        }
    }
    let counts_per_rev = match (raw.counts_per_rev, raw.load_counts_per_rev) {
        (Some(m), l) => Some((m, l.unwrap_or(m))),
        (None, Some(_)) => {
            return Err((
                "runtime.drive.load_counts_per_rev",
                "needs counts_per_rev (the motor encoder's) too".into(),
            ))
        }
        (None, None) => None,
    };
    let emulator_interface = match (&raw.emulator_interface, raw.spawn_emulator) {
        (Some(i), true) => Some(interface_name("runtime.drive.emulator_interface", i)?),
        (None, true) => {
            return Err((
                "runtime.drive.spawn_emulator",
                "the EtherCAT emulator needs `emulator_interface` (the other end of the link, \
                 e.g. a veth pair's peer)"
                    .into(),
            ))
        }
        (Some(_), false) => {
            return Err((
                "runtime.drive.emulator_interface",
                "only with spawn_emulator = true".into(),
            ))
        }
        (None, false) => None,
    };
    let f = &raw.faults;
    for (key, v) in [
        ("runtime.drive.faults.duplicate", f.duplicate),
        ("runtime.drive.faults.reorder", f.reorder),
    ] {
        if v != 0.0 {
            return Err((
                key,
                "the EtherCAT emulator injects drop, delay, corrupt, rx_drop, rx_corrupt and cut only \
                 (an EtherCAT frame is answered once, in order)".into(),
            ));
        }
    }
    Ok(Some(EthercatKeys {
        interface,
        position: raw.position.unwrap_or(0),
        emulator_interface,
        objects,
        vendor_id: raw.vendor_id.unwrap_or(EMULATOR_VENDOR_ID),
        product_code: raw.product_code.unwrap_or(EMULATOR_PRODUCT_CODE),
        counts_per_rev,
    }))
}

/// The integer objects carry a drive's own encoders: motor position and velocity (0x6064,
/// 0x606C) and load position and velocity (0x60E4, 0x60E5), read as x = [theta_m, omega_m,
/// theta_l, omega_l]. A plant whose state is laid out otherwise (the two-mass model's shaft
/// twist first) would take a motor angle for a twist: refused at the key.
pub(crate) fn check_integer_layout<const N: usize>(
    drive: &crate::runconfig::DriveSettings,
    state_names: &[&str; N],
) -> Result<(), KeyError> {
    const LAYOUT: [&str; 4] = ["theta_m", "omega_m", "theta_l", "omega_l"];
    match &drive.ethercat {
        Some(k) if k.objects == Objects::Integer && state_names[..] != LAYOUT[..] => Err((
            "runtime.drive.objects",
            format!(
                "the integer objects read the state as [{}], this plant's is [{}]: use \
                 objects = \"exact\"",
                LAYOUT.join(", "),
                state_names.join(", ")
            ),
        )),
        _ => Ok(()),
    }
}

/// The plant process's end of the EtherCAT link.
pub fn ethercat_settings<const N: usize, M: PlantFile<N>>(
    sc: &Scenario<N, M>,
    timing: &Timing,
) -> Result<EthercatSettings, String> {
    let ds = &sc.runtime.drive;
    let k = ds
        .ethercat
        .as_ref()
        .ok_or("[runtime.drive] ethercat needs an interface")?;
    let mut s = EthercatSettings::new(&k.interface, k.position, ds.ethercat_watchdog_ns(timing));
    s.vendor_id = k.vendor_id;
    s.product_code = k.product_code;
    s.objects = k.objects;
    s.counts_per_rev = k.counts_per_rev;
    s.handshake_timeout_ns = timing.connect_timeout_ns;
    s.finish_timeout_ns = 500_000_000;
    s.lost_after_ns = timing.peer_timeout_ns;
    // Realtime: a reply later than half a period is lost (the cycle must go on); lockstep:
    // lost after 50 ms, then `read_state` exchanges again until the peer timeout.
    s.exchange_timeout_ns = match timing.mode {
        Mode::Realtime => (timing.period_ns() / 2).max(200_000),
        Mode::Lockstep => 50_000_000,
    };
    s.state_bounds = crate::drivelink::drive_bounds(&sc.plant.state_limits())?;
    s.lockstep = timing.mode == Mode::Lockstep;
    s.watchdog_units()?;
    Ok(s)
}
