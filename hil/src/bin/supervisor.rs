//! The supervisor process: detector and Algorithm 1 or 2 on every state sample; writes the
//! run's trajectory.csv and summary.json. Entry: `hil::entry` (shared by the three process
//! binaries); role: `hil/src/entry/supervisor.rs`.

fn main() -> std::process::ExitCode {
    hil::entry::main(hil::runconfig::Role::Supervisor)
}
