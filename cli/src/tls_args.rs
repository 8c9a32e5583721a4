//! TLS flags of the farm: PEM files read and checked here, so a wrong file is named at start-up
//! rather than surfacing as a handshake failure on the first connection.

use anyhow::{bail, Context, Result};
use clap::Args;
use rustls_pki_types::pem::PemObject;
use rustls_pki_types::{CertificateDer, PrivateKeyDer};
use std::path::{Path, PathBuf};
use tonic::transport::{Certificate, ClientTlsConfig, Identity, ServerTlsConfig};

/// The coordinator's side: its certificate, and the CA that client certificates must chain to.
#[derive(Args, Clone, Default)]
pub struct ServerTlsArgs {
    /// Server certificate chain (PEM); turns on TLS for the gRPC listener. Needs --tls-key.
    #[arg(long, env = "UOP_TLS_CERT", value_name = "PEM", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// Private key of --tls-cert (PEM: PKCS#8, PKCS#1 or SEC1).
    #[arg(long, env = "UOP_TLS_KEY", value_name = "PEM", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Require client certificates signed by this CA (PEM): mutual TLS. Needs --tls-cert.
    #[arg(
        long,
        env = "UOP_TLS_CLIENT_CA",
        value_name = "PEM",
        requires = "tls_cert"
    )]
    pub tls_client_ca: Option<PathBuf>,
}

/// The client's side (`uop worker`, `uop farm status`), used when the URL is `https://`.
#[derive(Args, Clone, Default)]
pub struct ClientTlsArgs {
    /// CA certificate(s) that signed the coordinator's certificate (PEM)
    /// [default: the system's trusted roots].
    #[arg(long, env = "UOP_TLS_CA", value_name = "PEM")]
    pub tls_ca: Option<PathBuf>,
    /// Client certificate chain (PEM), for a coordinator that requires one. Needs --tls-key.
    #[arg(long, env = "UOP_TLS_CERT", value_name = "PEM", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// Private key of --tls-cert (PEM).
    #[arg(long, env = "UOP_TLS_KEY", value_name = "PEM", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Name to check the coordinator's certificate against [default: the URL's host].
    #[arg(long, env = "UOP_TLS_DOMAIN", value_name = "NAME")]
    pub tls_domain: Option<String>,
}

fn read(path: &Path, what: &str) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("cannot read {what} {}", path.display()))
}

/// A PEM file that holds at least one certificate, every one of them well-formed.
fn certificates(path: &Path, what: &str) -> Result<Vec<u8>> {
    let pem = read(path, what)?;
    let mut n = 0;
    for c in CertificateDer::pem_slice_iter(&pem) {
        c.with_context(|| format!("{what} {}: not valid PEM", path.display()))?;
        n += 1;
    }
    if n == 0 {
        bail!(
            "{what} {}: no PEM certificate (-----BEGIN CERTIFICATE-----) in it",
            path.display()
        );
    }
    Ok(pem)
}

fn private_key(path: &Path) -> Result<Vec<u8>> {
    let pem = read(path, "TLS key")?;
    PrivateKeyDer::from_pem_slice(&pem).map_err(|e| {
        anyhow::anyhow!(
            "TLS key {}: no PEM private key (PKCS#8, PKCS#1 or SEC1) in it ({e})",
            path.display()
        )
    })?;
    Ok(pem)
}

fn identity(cert: &Path, key: &Path) -> Result<Identity> {
    Ok(Identity::from_pem(
        certificates(cert, "TLS certificate")?,
        private_key(key)?,
    ))
}

impl ServerTlsArgs {
    pub fn config(&self) -> Result<Option<ServerTlsConfig>> {
        let (Some(cert), Some(key)) = (&self.tls_cert, &self.tls_key) else {
            return Ok(None);
        };
        let mut cfg = ServerTlsConfig::new().identity(identity(cert, key)?);
        if let Some(ca) = &self.tls_client_ca {
            cfg = cfg.client_ca_root(Certificate::from_pem(certificates(ca, "client CA")?));
        }
        Ok(Some(cfg))
    }
}

impl ClientTlsArgs {
    fn given(&self) -> bool {
        self.tls_ca.is_some() || self.tls_cert.is_some() || self.tls_domain.is_some()
    }

    /// TLS settings for `url`: none for `http://` (an error if TLS flags were given), the
    /// flags' or the system's roots for `https://`.
    pub fn config(&self, url: &str) -> Result<Option<ClientTlsConfig>> {
        let https = url.starts_with("https://");
        if !https {
            if self.given() {
                bail!("TLS options were given but the coordinator URL {url} is plain text; use https://");
            }
            return Ok(None);
        }
        let mut cfg = ClientTlsConfig::new();
        cfg = match &self.tls_ca {
            Some(ca) => cfg.ca_certificate(Certificate::from_pem(certificates(ca, "TLS CA")?)),
            None => cfg.with_native_roots(),
        };
        if let (Some(cert), Some(key)) = (&self.tls_cert, &self.tls_key) {
            cfg = cfg.identity(identity(cert, key)?);
        }
        if let Some(d) = &self.tls_domain {
            cfg = cfg.domain_name(d.clone());
        }
        Ok(Some(cfg))
    }
}
