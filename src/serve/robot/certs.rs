//! `hoi fleet certs`: the keys of a fleet that leaves loopback. One CA for
//! the fleet and, for each robot, a certificate whose common name is the
//! robot's id, signed by it: with them (`hoi robot --tls DIR`) robots speak
//! mutual TLS, so a machine without a certificate of the fleet cannot
//! connect, and each robot lets a peer publish only under the id its
//! certificate names (zenoh's access control on certificate common names).
//!
//! ECDSA P-256 keys (rcgen on ring, the crypto rustls already builds), so a
//! user needs no openssl recipe. The folder is created readable by its owner
//! only, and every key file is written mode 0600.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, Result, anyhow, bail};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};

/// What `hoi fleet certs` runs with: its flags as plain values (`cli/fleet.rs`).
#[derive(Debug)]
pub struct CertsOptions {
    /// The robots' ids, comma-separated: the model's robots (r0,r1,r2).
    pub robots: Vec<String>,
    /// The folder for ca.pem (the fleet's CA, on every robot), ca.key (keep
    /// it off the robots) and ROBOT.pem / ROBOT.key for each robot.
    pub out: PathBuf,
    /// Years the certificates are valid.
    pub years: u16,
    /// Replace certificates hoi wrote there before (never a file it did not write).
    pub force: bool,
}

/// The CA's file names in a fleet folder.
pub const CA_CERT: &str = "ca.pem";
pub const CA_KEY: &str = "ca.key";

/// A robot id as certificates and key expressions can both carry it.
pub fn check_robot_id(id: &str) -> Result<()> {
    if id.is_empty()
        || id.len() > 64
        || !id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        bail!(
            "robot id {id:?}: expected 1 to 64 letters, digits, _ or - (it names a certificate and a zenoh key)"
        );
    }
    Ok(())
}

/// Today as (year, month, day), from the system clock.
fn today() -> (i32, u8, u8) {
    let days = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() / 86_400) as i64;
    // Howard Hinnant's civil-from-days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u8;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u8;
    let y = (yoe + era * 400 + i64::from(m <= 2)) as i32;
    (y, m, d)
}

fn validity(params: &mut CertificateParams, years: u16) {
    let (y, m, d) = today();
    params.not_before = rcgen::date_time_ymd(y, m, d.min(28));
    params.not_after = rcgen::date_time_ymd(y + i32::from(years), m, d.min(28));
}

pub fn run(opts: &CertsOptions) -> Result<()> {
    let mut robots = opts.robots.clone();
    for r in &robots {
        check_robot_id(r)?;
    }
    robots.sort();
    robots.dedup();
    if robots.len() != opts.robots.len() {
        bail!("--robots names a robot twice: {}", opts.robots.join(","));
    }
    let mut files = vec![CA_CERT.to_string(), CA_KEY.to_string()];
    for r in &robots {
        files.push(format!("{r}.pem"));
        files.push(format!("{r}.key"));
    }
    let existing: Vec<&String> = files.iter().filter(|f| opts.out.join(f).exists()).collect();
    if !existing.is_empty() && !opts.force {
        bail!(
            "{} already holds {}: pass --force to replace the certificates hoi wrote there (the old ones stop being accepted by robots given the new ca.pem)",
            opts.out.display(),
            existing
                .iter()
                .map(|s| s.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    for f in &files {
        crate::files::check_replaceable(&opts.out.join(f))?;
    }
    if !opts.out.exists() {
        std::fs::create_dir_all(&opts.out)
            .with_context(|| format!("cannot create {}", opts.out.display()))?;
        restrict(&opts.out, 0o700)?;
    }
    let err = |e: rcgen::Error| anyhow!("cannot make a certificate: {e}");
    let ca_key = KeyPair::generate().map_err(err)?;
    let mut ca = CertificateParams::new(Vec::<String>::new()).map_err(err)?;
    ca.distinguished_name
        .push(DnType::CommonName, "hoi fleet CA");
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    validity(&mut ca, opts.years);
    let ca_cert = ca.self_signed(&ca_key).map_err(err)?;
    write_key(&opts.out.join(CA_KEY), &ca_key.serialize_pem())?;
    crate::files::write_data(&opts.out.join(CA_CERT), ca_cert.pem().as_bytes())?;
    let issuer = Issuer::new(ca, ca_key);
    for r in &robots {
        let key = KeyPair::generate().map_err(err)?;
        // The id is both the common name (what access control reads) and a
        // DNS name (what a peer that verifies names on connect checks).
        let mut params = CertificateParams::new(vec![r.clone()]).map_err(err)?;
        params
            .distinguished_name
            .push(DnType::CommonName, r.as_str());
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        validity(&mut params, opts.years);
        let cert = params.signed_by(&key, &issuer).map_err(err)?;
        write_key(&opts.out.join(format!("{r}.key")), &key.serialize_pem())?;
        crate::files::write_data(&opts.out.join(format!("{r}.pem")), cert.pem().as_bytes())?;
    }
    eprintln!(
        "wrote a fleet CA and certificates for {} to {} (valid {} years): give each robot ca.pem, ROBOT.pem and ROBOT.key, and run it with --tls DIR; keep ca.key off the robots",
        robots.join(", "),
        opts.out.display(),
        opts.years
    );
    Ok(())
}

/// A private key, readable by its owner only.
fn write_key(path: &Path, pem: &str) -> Result<()> {
    crate::files::write_data(path, pem.as_bytes())?;
    restrict(path, 0o600)
}

#[cfg(unix)]
fn restrict(path: &Path, mode: u32) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode))
        .with_context(|| format!("cannot restrict {}", path.display()))
}

#[cfg(not(unix))]
fn restrict(_: &Path, _: u32) -> Result<()> {
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn today_is_a_date() {
        let (y, m, d) = today();
        assert!((2024..2200).contains(&y), "{y}");
        assert!((1..=12).contains(&m) && (1..=31).contains(&d));
    }

    #[test]
    fn robot_ids_that_would_break_a_key_are_refused() {
        check_robot_id("r0").unwrap();
        check_robot_id("arm-2_b").unwrap();
        for bad in ["", "r/0", "r*", "a b", "é"] {
            assert!(check_robot_id(bad).is_err(), "{bad:?}");
        }
    }
}
