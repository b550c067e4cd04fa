//! `hil drive-key FILE`: a key file for the udp drive link.

use std::path::Path;
use std::process::ExitCode;

pub fn run(file: &Path) -> Result<ExitCode, String> {
    drive::session::write_key(file)
        .map(|_| ExitCode::SUCCESS)
        .map_err(|e| format!("{}: {e}", file.display()))
}
