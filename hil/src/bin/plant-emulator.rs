//! The plant process: owns the clock, reads x_k from the drive, publishes it, writes torque k.
//! Entry: `hil::entry` (shared by the three process binaries); role: `hil/src/entry/plant.rs`.

fn main() -> std::process::ExitCode {
    hil::entry::main(hil::runconfig::Role::Plant)
}
