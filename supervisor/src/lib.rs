//! Supervisory fault-tolerant control after Yang, Jiang and Staroswiecki, "Supervisory fault
//! tolerant control for a class of uncertain nonlinear systems", Automatica 45 (2009) 2319-2324.
//!
//! What this crate is for: the bank of pre-computed controllers with certified Lyapunov bounds
//! ([`bank`], [`certificate`]), their design from a plant file ([`design`], [`lmi`]), the detector of law
//! (6) ([`detector`]), the dwell conditions (14)/(17) ([`dwell`]) and the switching logic of
//! Algorithms 1 and 2 as an allocation-free state machine ([`algorithm`]), the standard FI
//! baseline ([`isolation`], [`strategy`]), the observer of section 3.4 ([`observer`]) and the
//! per-tick nodes of the controller side ([`node::SupervisorNode`], [`node::BankNode`]).
//! What it is not for: simulation loops, processes, IPC, clocks or files other than
//! `bank.toml`; the same nodes run in the deterministic simulator (`hil sim`) and in the
//! real-time processes, whose cycles are the `executor` crate's.
//! It knows a plant only through `plant_emulator::PlantModel<N>`: every type on the cyclic
//! path is generic over the state dimension N (`SVector<f64, N>`, monomorphized per plant,
//! allocation-free), and the dense solvers of the design live in [`linalg`].
//!
//! | paper | here |
//! |---|---|
//! | u_i(x), controller i | [`bank::Controller::torque`] (`u = -K_i x`) |
//! | V_i(x) = x'H_i x | [`bank::Controller::lyapunov`] |
//! | phi1_i, l_i, (4) | [`certificate::Certificate::matched_bound`], `decay` |
//! | phi2_i, m_i, (5) | [`certificate::Certificate::growth_bound`], `growth` |
//! | xi_i, n_i, Assumption 3 | [`certificate::Certificate::prune_bound`], `prune` |
//! | gamma(dbar) | `gamma`, `gamma_growth`, `gamma_prune` |
//! | chi (12), beta (Theorem 1) | [`bank::Bank::chi`], [`bank::Bank::beta`] |
//! | right side of (14)/(17) | [`dwell::budget`] |
//! | law (6) | [`detector::Detector`] |
//! | M*, sigma(t), s | `Supervisor::mstar`, [`algorithm::Supervisor::active`], `Supervisor::s` |
//! | J_i (Remark 4), (13), (15) | [`policy::Policy`] |
//! | sigma(t_f), the fault episode (departure) | `Supervisor::episode`, [`algorithm::Event::Exhausted`] |
//! | premise of a regional certificate (departure) | [`bank::Premise`], [`algorithm::Event::Premise`], `Controller::global` |
//! | H_i by LMI / GEVP (Jiang et al. 2006 omitted in the paper) | [`lmi::best_rate`], [`design`] |
//!
//! ```
//! use supervisor::dwell;
//! // The paper's Algorithm 1 example: dwells of u2, u3, u4 after detection at 2.343 s.
//! let plan = dwell::plan(5, 6.5, 1.0, &[6.2893, 18.8439, 1.4031], 2.343).unwrap();
//! assert!((plan.final_start - 2.7445).abs() < 5e-5);
//! ```

pub mod algorithm;
pub mod bank;
pub mod certificate;
pub mod design;
pub mod detector;
pub mod dwell;
pub mod isolation;
pub mod linalg;
pub mod lmi;
pub mod node;
pub mod observer;
pub mod policy;
pub mod strategy;

pub use algorithm::{Algorithm, Decision, Event, Supervisor, SupervisorConfig, Why};
pub use bank::{Bank, Controller, GlobalCertificate, Premise, MAX_CONTROLLERS};
pub use certificate::Certificate;
pub use detector::Reference;
pub use policy::Policy;
pub use strategy::{Choice, Strategy};
