//! `config`: the whole configuration tree as documented TOML.

use anyhow::bail;

use super::Ctx;

#[derive(clap::Args)]
pub struct Args {
    /// Print the defaults (without it: the tree `--config` gave, defaults filled in).
    #[arg(long)]
    defaults: bool,
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    if ctx.json {
        bail!("config prints TOML; --json does not apply");
    }
    let cfg = if a.defaults {
        Default::default()
    } else {
        ctx.cfg.clone()
    };
    print!("{}", asparagus_vision::Config::to_documented_toml(&cfg)?);
    Ok(())
}
