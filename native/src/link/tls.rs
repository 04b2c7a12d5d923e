//! The front's TLS: a certificate and key given by path, or a self-signed pair generated on
//! the first start and kept beside the users file. Either way the certificate's SHA-256
//! fingerprint is printed at start, so a supervisor can compare it with what the browser shows
//! before trusting a self-signed one.

use crate::store::{write_atomically, write_private_atomically};
use rustls_pki_types::pem::PemObject;
use rustls_pki_types::{CertificateDer, PrivateKeyDer};
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    #[error("the TLS certificate {path}: {why}")]
    Certificate { path: PathBuf, why: String },
    #[error("the TLS key {path}: {why}")]
    Key { path: PathBuf, why: String },
    #[error("generating a self-signed certificate: {0}")]
    Generate(String),
    #[error("writing {path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
    #[error("the TLS certificate and key do not go together: {0}")]
    Config(String),
}

/// A server identity ready to accept connections.
#[derive(Clone)]
pub struct TlsIdentity {
    pub config: Arc<rustls::ServerConfig>,
    /// SHA-256 of the certificate, as browsers show it: `AB:CD:…`.
    pub fingerprint: String,
    pub cert_path: PathBuf,
    /// Whether this start generated the certificate.
    pub generated: bool,
}

impl std::fmt::Debug for TlsIdentity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TlsIdentity")
            .field("fingerprint", &self.fingerprint)
            .field("cert_path", &self.cert_path)
            .finish()
    }
}

/// The SHA-256 fingerprint of a DER certificate, colon-separated upper-case hex.
pub fn fingerprint(der: &[u8]) -> String {
    ring::digest::digest(&ring::digest::SHA256, der)
        .as_ref()
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect::<Vec<_>>()
        .join(":")
}

/// The crypto provider for both ends. ring has no post-quantum key exchange, hence its
/// deprecation; aws-lc-rs has one but needs a C and CMake build on every machine that builds
/// Saner. A supervisor's page carries no long-lived secret worth harvesting now and
/// decrypting later.
fn provider() -> Arc<rustls::crypto::CryptoProvider> {
    #[allow(deprecated)]
    Arc::new(rustls::crypto::ring::default_provider())
}

/// A TLS client that trusts exactly `certs` (self-signed ones: the front's, the plugin's).
pub fn client_trusting(certs: &[CertificateDer<'static>]) -> Result<tokio_rustls::TlsConnector, TlsError> {
    let mut roots = rustls::RootCertStore::empty();
    for cert in certs {
        roots
            .add(cert.clone())
            .map_err(|e| TlsError::Config(e.to_string()))?;
    }
    let config = rustls::ClientConfig::builder_with_provider(provider())
        .with_safe_default_protocol_versions()
        .map_err(|e| TlsError::Config(e.to_string()))?
        .with_root_certificates(roots)
        .with_no_client_auth();
    Ok(tokio_rustls::TlsConnector::from(Arc::new(config)))
}

/// [`client_trusting`] the certificates in a PEM file.
pub fn client_trusting_file(path: &Path) -> Result<tokio_rustls::TlsConnector, TlsError> {
    let certs: Vec<CertificateDer<'static>> = CertificateDer::pem_file_iter(path)
        .and_then(|i| i.collect::<Result<_, _>>())
        .map_err(|e| TlsError::Certificate {
            path: path.to_owned(),
            why: e.to_string(),
        })?;
    client_trusting(&certs)
}

/// Load a certificate chain and its key from PEM files.
pub fn load(cert_path: &Path, key_path: &Path) -> Result<TlsIdentity, TlsError> {
    let cert_error = |why: String| TlsError::Certificate {
        path: cert_path.to_owned(),
        why,
    };
    let certs: Vec<CertificateDer<'static>> = CertificateDer::pem_file_iter(cert_path)
        .map_err(|e| cert_error(e.to_string()))?
        .collect::<Result<_, _>>()
        .map_err(|e| cert_error(e.to_string()))?;
    let first = certs
        .first()
        .ok_or_else(|| cert_error("no PEM certificate in it".into()))?;
    let fingerprint = fingerprint(first.as_ref());
    let key = PrivateKeyDer::from_pem_file(key_path).map_err(|e| TlsError::Key {
        path: key_path.to_owned(),
        why: e.to_string(),
    })?;
    let config = rustls::ServerConfig::builder_with_provider(provider())
        .with_safe_default_protocol_versions()
        .map_err(|e| TlsError::Config(e.to_string()))?
        .with_no_client_auth()
        .with_single_cert(certs, key)
        .map_err(|e| TlsError::Config(e.to_string()))?;
    Ok(TlsIdentity {
        config: Arc::new(config),
        fingerprint,
        cert_path: cert_path.to_owned(),
        generated: false,
    })
}

/// The self-signed pair in `dir` (`tls-cert.pem`, `tls-key.pem`), generated for `names` (DNS
/// names or IP addresses) when it is not there yet.
pub fn load_or_generate(dir: &Path, names: &[String]) -> Result<TlsIdentity, TlsError> {
    let cert_path = dir.join("tls-cert.pem");
    let key_path = dir.join("tls-key.pem");
    if cert_path.exists() || key_path.exists() {
        // One without the other is an error, not a reason to overwrite the one there.
        return load(&cert_path, &key_path);
    }
    let mut params =
        rcgen::CertificateParams::new(names.to_vec()).map_err(|e| TlsError::Generate(e.to_string()))?;
    params
        .distinguished_name
        .push(rcgen::DnType::CommonName, "Saner agent (self-signed)");
    let key = rcgen::KeyPair::generate().map_err(|e| TlsError::Generate(e.to_string()))?;
    let cert = params
        .self_signed(&key)
        .map_err(|e| TlsError::Generate(e.to_string()))?;
    std::fs::create_dir_all(dir).map_err(|source| TlsError::Write {
        path: dir.to_owned(),
        source,
    })?;
    // The key first: a crash between the two leaves a key without a certificate, which the
    // next start reports rather than pairing a certificate with a key it never had.
    write_private_atomically(&key_path, key.serialize_pem().as_bytes()).map_err(|source| {
        TlsError::Write {
            path: key_path.clone(),
            source,
        }
    })?;
    write_atomically(&cert_path, cert.pem().as_bytes()).map_err(|source| TlsError::Write {
        path: cert_path.clone(),
        source,
    })?;
    let mut identity = load(&cert_path, &key_path)?;
    identity.generated = true;
    Ok(identity)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_self_signed_pair_is_generated_once_and_kept() {
        let dir = crate::store::tests::tempdir();
        let names = vec!["localhost".to_owned(), "127.0.0.1".to_owned()];
        let first = load_or_generate(&dir, &names).expect("generated");
        assert!(first.generated);
        assert_eq!(first.fingerprint.len(), 32 * 3 - 1);
        let again = load_or_generate(&dir, &names).expect("loaded");
        assert!(!again.generated);
        assert_eq!(again.fingerprint, first.fingerprint, "the same certificate");
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(dir.join("tls-key.pem"))
            .expect("key")
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600);

        // A lone key is refused, and left alone.
        std::fs::remove_file(dir.join("tls-cert.pem")).expect("remove");
        assert!(matches!(
            load_or_generate(&dir, &names),
            Err(TlsError::Certificate { .. })
        ));
        assert!(dir.join("tls-key.pem").exists());
        // Garbage in place of a certificate is refused with its path.
        std::fs::write(dir.join("tls-cert.pem"), "not a certificate").expect("write");
        let e = load_or_generate(&dir, &names).expect_err("refused");
        assert!(e.to_string().contains("tls-cert.pem"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
