//! `evdp study` (placeholder, being written).
use crate::CliResult;
use clap::Args;

#[derive(Args, Debug)]
pub struct StudyArgs {}

pub fn cmd_study(_a: &StudyArgs) -> CliResult<()> {
    Err(crate::bad_input(anyhow::anyhow!("evdp study is not implemented yet")))
}
