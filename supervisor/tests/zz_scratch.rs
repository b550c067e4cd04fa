use std::path::Path;
use nalgebra::Matrix4;
use plant_emulator::PlantConfig;
use supervisor::observer::{Observer, ObserverConfig};
#[test]
fn scratch() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let plant = PlantConfig::load(&root.join("config/plant.toml")).unwrap();
    for (q, r) in [([1e-8,1e-4,1e-8,1e-4],1e-6), ([1e-6,1e-2,1e-6,1e-2],1e-6), ([1e-4,1e-2,1e-4,1e-2],1e-6), ([1e-6,1e-3,1e-6,1e-3],1e-8)] {
        let cfg = ObserverConfig { process_weight: q, measurement_weight: [r;4], ..Default::default() };
        let obs = Observer::new(&plant, [true,false,true,false], cfg).unwrap();
        let l = *obs.gain();
        let sel = Matrix4::from_diagonal(&nalgebra::Vector4::new(1.0,0.0,1.0,0.0));
        let (a, _) = plant_emulator::model::linear(&plant.nominal, plant.spring_sign, 0.0);
        let f = (a * 1e-3).exp();
        let m = (Matrix4::identity() - l*sel) * f;
        let ev: Vec<String> = m.complex_eigenvalues().iter().map(|z| format!("{:.2}", z.ln() / 1e-3)).collect();
        eprintln!("q={q:?} r={r}: rho {} rates {:?} b0 {:.3} binf {:.4}", obs.contraction(), ev, obs.error_bound(0.0), obs.error_bound(1e4));
    }
}
