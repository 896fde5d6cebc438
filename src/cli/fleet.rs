//! `hoi fleet certs`: the keys of a fleet that leaves loopback.

use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;

use crate::serve::robot::certs::{self, CertsOptions};

#[derive(Subcommand, Debug)]
pub enum FleetKind {
    /// A fleet CA and one certificate per robot (its id as common name), for
    /// hoi robot --tls: mutual TLS, each robot publishing only as itself.
    #[command(
        after_help = "Example:\n  hoi fleet certs --robots r0,r1,r2 --out fleet\n  hoi robot --run runs/fleet --robot r0 --input replay.csv --tls fleet --listen tls/192.168.1.10:7447"
    )]
    Certs(CertsArgs),
}

#[derive(clap::Args, Debug)]
pub struct CertsArgs {
    /// The robots' ids, comma-separated: the model's robots (r0,r1,r2).
    #[arg(long, value_delimiter = ',', required = true)]
    robots: Vec<String>,
    /// The folder for ca.pem (the fleet's CA, on every robot), ca.key (keep
    /// it off the robots) and ROBOT.pem / ROBOT.key for each robot.
    #[arg(long)]
    out: PathBuf,
    /// Years the certificates are valid.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u16).range(1..=100))]
    years: u16,
    /// Replace certificates hoi wrote there before (never a file it did not write).
    #[arg(long)]
    force: bool,
}

pub fn run(kind: FleetKind) -> Result<()> {
    match kind {
        FleetKind::Certs(a) => certs::run(&CertsOptions {
            robots: a.robots,
            out: a.out,
            years: a.years,
            force: a.force,
        }),
    }
}
