//! A custom plant: a pendulum driven by a motor, behind the same `PlantModel` interface as the
//! shipped plants, with a bank designed for it by the same method as `hil design`, and one
//! closed-loop run checked against its controller's certificate (4).
//!
//! `x = [theta, omega]` (N = 2), `theta' = omega`,
//! `omega' = -(g/l) sin(theta) - (b/J) omega + (c/J) u + d`.
//! The sin term is a sector nonlinearity: `sin(theta) = sigma theta` with `sigma` in
//! `[min sin(z)/z, 1]` everywhere and in `[sin(r)/r, 1]` on `|theta| <= r`, so design certifies
//! the linear family `A(p, sigma)` at every vertex of each fault mode's box times the sector.
//! Fault modes over theta = (b, c): friction up, actuator gain down, and the healthy mode.
//!
//! `cargo run -p examples --example custom_plant`, from the workspace root.

use nalgebra::{Matrix2, Vector2};
use plant_emulator::model::sinc;
use plant_emulator::{Disturbance, Plant, PlantModel, Sector, MAX_THETA, SIN_SECTOR_MIN};
use supervisor::design::{self, DesignSettings};

#[derive(Debug, Clone, Copy, PartialEq)]
struct Params {
    /// g/l [1/s^2].
    g_l: f64,
    /// Inertia J [kg m^2].
    j: f64,
    /// Viscous friction b [N m s/rad].
    b: f64,
    /// Actuator gain c [N m per unit command].
    c: f64,
}

/// The plant file of this example, written as code: nominal parameters and the mode boxes.
#[derive(Debug, Clone)]
struct Pendulum {
    nominal: Params,
    /// (name, [b box, c box]); the healthy mode last.
    modes: Vec<(&'static str, [[f64; 2]; 2])>,
}

impl Pendulum {
    fn new() -> Pendulum {
        let nominal = Params {
            g_l: 9.81,
            j: 0.05,
            b: 0.02,
            c: 1.0,
        };
        Pendulum {
            nominal,
            modes: vec![
                ("friction", [[0.2, 0.3], [1.0, 1.0]]),
                ("gain-loss", [[0.02, 0.02], [0.4, 0.6]]),
                ("healthy", [[0.02, 0.02], [1.0, 1.0]]),
            ],
        }
    }
}

impl PlantModel<2> for Pendulum {
    type Params = Params;

    fn model_name(&self) -> &'static str {
        "pendulum (example)"
    }
    fn state_names(&self) -> [&'static str; 2] {
        ["theta", "omega"]
    }
    fn state_units(&self) -> [&'static str; 2] {
        ["rad", "rad/s"]
    }
    fn nominal(&self) -> Params {
        self.nominal
    }
    fn derivative(&self, p: &Params, x: &Vector2<f64>, u: f64, d: f64) -> Vector2<f64> {
        Vector2::new(
            x[1],
            -p.g_l * x[0].sin() - p.b / p.j * x[1] + p.c / p.j * u + d,
        )
    }
    fn linear(&self, p: &Params, sigma: f64) -> (Matrix2<f64>, Vector2<f64>) {
        let a = Matrix2::new(0.0, 1.0, -p.g_l * sigma, -p.b / p.j);
        (a, Vector2::new(0.0, p.c / p.j))
    }
    fn disturbance_input(&self) -> Vector2<f64> {
        Vector2::new(0.0, 1.0)
    }
    fn sector(&self) -> Option<Sector> {
        Some(Sector {
            state_index: 0,
            global: [SIN_SECTOR_MIN, 1.0],
            sigma: sinc,
            state_name: "theta",
        })
    }
    fn slope_range(&self) -> [f64; 2] {
        [-1.0, 1.0]
    }
    fn dbar(&self) -> f64 {
        0.01
    }
    fn theta_names(&self) -> &'static [&'static str] {
        &["b", "c"]
    }
    fn with_theta(&self, theta: &[f64; MAX_THETA]) -> Params {
        Params {
            b: theta[0],
            c: theta[1],
            ..self.nominal
        }
    }
    fn mode_count(&self) -> usize {
        self.modes.len()
    }
    fn mode_name(&self, mode: usize) -> &str {
        self.modes[mode].0
    }
    fn mode_box(&self, mode: usize) -> [[f64; 2]; MAX_THETA] {
        let [b, c] = self.modes[mode].1;
        [b, c, [0.0; 2], [0.0; 2]]
    }
    // The isolation baseline's regressors (unused by design, required by the interface).
    fn regressor(&self, q: usize, x: &Vector2<f64>, u: f64) -> Vector2<f64> {
        let j = self.nominal.j;
        match q {
            0 => Vector2::new(0.0, -x[1] / j),
            _ => Vector2::new(0.0, u / j),
        }
    }
    fn regressor_growth(&self, q: usize, v: &Vector2<f64>) -> Vector2<f64> {
        match q {
            0 => Vector2::new(0.0, v[1] / self.nominal.j),
            _ => Vector2::zeros(),
        }
    }
    fn jacobian_abs_bound(&self) -> Matrix2<f64> {
        let p = &self.nominal;
        Matrix2::new(0.0, 1.0, p.g_l, 0.3 / p.j)
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let plant = Pendulum::new();
    let settings: DesignSettings = toml::from_str(
        r#"
        method = "lqr-gevp"
        alpha = 1.0
        q = [10.0, 1.0]
        r = 0.1
        disturbance_split = 0.1
        growth_floor = 0.1
        beta = 6.5
        region_theta_l_max = 1.0
        premise_guard = 0.01
        global_decay_fraction = 0.5
        growth_cap = 20.0
        prune_cap = 100.0
        "#,
    )?;
    let bank = design::design(&plant, "examples/custom_plant.rs", &settings)?;
    println!(
        "{:<4} {:<10} {:>9} {:>9} {:>10}",
        "", "mode", "decay l", "growth m", "gamma"
    );
    for c in &bank.controllers {
        let k = &c.certificate;
        println!(
            "{:<4} {:<10} {:>9.3} {:>9.3} {:>10.3e}",
            c.name, c.mode, k.decay, k.growth, k.gamma
        );
    }

    // The healthy mode's controller on the healthy plant from theta = 0.5 rad: V_i(x(t)) stays
    // under the certificate's bound (4) (no disturbance injected, so gamma is slack).
    let u = bank.controllers.last().expect("a healthy controller");
    let mut p = Plant::new(&plant, Vector2::new(0.5, 0.0), None, Disturbance::none());
    let (dt, v0) = (1e-3, u.lyapunov(&p.state()));
    let mut worst = f64::NEG_INFINITY;
    for k in 0..2000 {
        let x = p.state();
        let t = k as f64 * dt;
        worst = worst.max(u.lyapunov(&x) / u.certificate.matched_bound(v0, t));
        p.step(u.torque(&x), dt);
    }
    println!(
        "{} on the healthy plant, 2 s: max V/bound = {worst:.3} (<= 1: the certificate holds), \
         final |theta| = {:.2e} rad",
        u.name,
        p.state()[0].abs()
    );
    Ok(())
}
