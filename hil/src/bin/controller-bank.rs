//! The controller-bank process: every candidate torque, and the one the supervisor selects.
//! Entry: `hil::entry` (shared by the three process binaries); role: `hil/src/entry/bank.rs`.

fn main() -> std::process::ExitCode {
    hil::entry::main(hil::runconfig::Role::Bank)
}
