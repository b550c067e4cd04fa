//! The shipped `config/plant.toml` carries the paper's values (notes section 8).

use plant_emulator::{DisturbanceSpec, FaultSpec, PlantConfig, SpringSign, SIN_SECTOR_MIN};

fn shipped() -> PlantConfig {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/plant.toml");
    PlantConfig::load(path.as_ref()).unwrap_or_else(|e| panic!("{e}"))
}

fn close(a: [f64; 2], b: [f64; 2]) -> bool {
    (a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12
}

#[test]
fn shipped_config_has_the_papers_values() {
    let cfg = shipped();
    let n = cfg.nominal;
    assert_eq!(
        [n.jm, n.jl, n.k, n.b, n.c, n.mgh],
        [0.935, 23.303, 45.44, 1.169, 20.196, 7.76]
    );
    assert_eq!(cfg.spring_sign, SpringSign::Physical);
    assert_eq!(cfg.dbar, 0.017);
    assert_eq!(cfg.sector_min, SIN_SECTOR_MIN);
    assert_eq!(cfg.substeps, 1);
    assert_eq!(
        cfg.disturbance,
        DisturbanceSpec::LinkMassError { fraction: 0.1 }
    );
    assert_eq!(cfg.modes.len(), 5);
    assert_eq!(cfg.healthy_mode(), 4);
    let pt = |v: f64| [v, v];
    let want = [
        ([10.0, 15.0], pt(n.k), pt(n.c)),
        (pt(n.b), [11.36, 22.72], pt(n.c)),
        (pt(n.b), [22.72, 34.08], pt(n.c)),
        (pt(n.b), pt(n.k), [30.0, 40.0]),
        (pt(n.b), pt(n.k), pt(n.c)),
    ];
    for (i, (m, (b, k, c))) in cfg.modes.iter().zip(want).enumerate() {
        assert!(
            close(m.b, b) && close(m.k, k) && close(m.c, c),
            "mode {}: {m:?}",
            i + 1
        );
        assert_eq!(m.healthy, i == 4);
        assert_eq!(m.vertices(&n).len(), if i == 4 { 1 } else { 2 });
    }
}

#[test]
fn the_papers_fault_resolves() {
    let cfg = shipped();
    let spec = FaultSpec {
        mode: 1,
        onset_s: 1.5,
        b: Some(11.69),
        ..Default::default()
    };
    let f = spec.resolve(&cfg).unwrap();
    assert_eq!((f.mode, f.onset_s), (0, 1.5));
    assert_eq!(
        f.params,
        plant_emulator::Params {
            b: 11.69,
            ..cfg.nominal
        }
    );
    assert!(cfg.modes[0].contains(&f.params));
}

#[test]
fn resolve_defaults_and_scales() {
    let cfg = shipped();
    // Unspecified: the interval center for the faulty parameter, nominal for the others.
    let f = FaultSpec {
        mode: 2,
        onset_s: 0.0,
        ..Default::default()
    }
    .resolve(&cfg)
    .unwrap();
    assert!((f.params.k - 0.375 * 45.44).abs() < 1e-12);
    assert_eq!((f.params.b, f.params.c), (cfg.nominal.b, cfg.nominal.c));
    let f = FaultSpec {
        mode: 3,
        onset_s: 2.0,
        k_scale: Some(0.6),
        ..Default::default()
    }
    .resolve(&cfg)
    .unwrap();
    assert!((f.params.k - 0.6 * 45.44).abs() < 1e-12);
    // Boundary values written in decimal are inside.
    for k in [11.36, 22.72] {
        FaultSpec {
            mode: 2,
            onset_s: 0.0,
            k: Some(k),
            ..Default::default()
        }
        .resolve(&cfg)
        .unwrap();
    }
}

#[test]
fn resolve_rejects_with_a_message_naming_the_problem() {
    let cfg = shipped();
    let reject = |spec: FaultSpec| spec.resolve(&cfg).unwrap_err();
    let e = reject(FaultSpec {
        mode: 1,
        onset_s: 1.5,
        b: Some(9.0),
        ..Default::default()
    });
    assert!(e.contains("b = 9") && e.contains("[10, 15]"), "{e}");
    let e = reject(FaultSpec {
        mode: 1,
        onset_s: 1.5,
        k: Some(40.0),
        ..Default::default()
    });
    assert!(e.contains("k = 40") && e.contains("[45.44, 45.44]"), "{e}");
    let e = reject(FaultSpec {
        mode: 4,
        onset_s: 0.0,
        c_scale: Some(1.0),
        ..Default::default()
    });
    assert!(e.contains("c = 20.196") && e.contains("[30, 40]"), "{e}");
    let e = reject(FaultSpec {
        mode: 1,
        onset_s: 0.0,
        b: Some(11.0),
        b_scale: Some(10.0),
        ..Default::default()
    });
    assert!(e.contains("not both"), "{e}");
    assert!(reject(FaultSpec {
        mode: 5,
        onset_s: 1.0,
        ..Default::default()
    })
    .contains("fault-free"));
    assert!(reject(FaultSpec {
        mode: 0,
        onset_s: 1.0,
        ..Default::default()
    })
    .contains("mode = 0"));
    assert!(reject(FaultSpec {
        mode: 6,
        onset_s: 1.0,
        ..Default::default()
    })
    .contains("1..=5"));
    assert!(reject(FaultSpec {
        mode: 1,
        onset_s: -1.0,
        ..Default::default()
    })
    .contains("onset_s"));
    assert!(reject(FaultSpec {
        mode: 1,
        onset_s: f64::NAN,
        ..Default::default()
    })
    .contains("onset_s"));
}

#[test]
fn fault_spec_parses_from_toml_and_rejects_unknown_keys() {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Scenario {
        fault: FaultSpec,
    }
    let path = std::path::Path::new("scenario.toml");
    let (s, _): (Scenario, _) =
        runtime::config::parse(path, "[fault]\nmode = 1\nonset_s = 1.5\nb = 11.69\n").unwrap();
    assert_eq!(s.fault.b, Some(11.69));
    let err =
        runtime::config::parse::<Scenario>(path, "[fault]\nmode = 1\nonset_s = 1.5\nbb = 11.69\n")
            .err()
            .unwrap();
    assert_eq!(
        (err.key.as_deref(), err.line),
        (Some("bb"), Some(4)),
        "{err}"
    );
}
