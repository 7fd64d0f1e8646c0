//! Why a TLS worker refused us, in words.
//!
//! With TLS 1.3 a client finishes its side of the handshake before the
//! server has judged the client's certificate; a worker that rejects it
//! sends an alert that the gRPC channel reports only as "connection
//! closed". When a handshake (`Hello`) fails on a transport error, the farm
//! runs [`TlsCheck::diagnose`]: a bare TLS connection with the same
//! certificates that reads the worker's first answer, which is that alert.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use tokio::io::AsyncReadExt;
use tokio_rustls::rustls::{
    self,
    pki_types::{pem::PemObject, CertificateDer, PrivateKeyDer, ServerName},
    AlertDescription,
};

use super::EvalError;

/// A rustls client configured like the farm's channels.
#[derive(Clone)]
pub(crate) struct TlsCheck {
    connector: tokio_rustls::TlsConnector,
}

impl std::fmt::Debug for TlsCheck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("TlsCheck")
    }
}

fn read(path: &Path, flag: &str) -> Result<Vec<u8>, EvalError> {
    std::fs::read(path).map_err(|e| EvalError::Config(format!("--{flag} {}: {e}", path.display())))
}

impl TlsCheck {
    /// The CA to trust and, for mutual TLS, the client certificate and key.
    pub(crate) fn new(ca: &Path, identity: Option<(&Path, &Path)>) -> Result<Self, EvalError> {
        let bad = |flag: &str, path: &Path, e: String| {
            EvalError::Config(format!("--{flag} {}: {e}", path.display()))
        };
        let mut roots = rustls::RootCertStore::empty();
        let pem = read(ca, "tls-ca")?;
        let mut found = 0;
        for cert in CertificateDer::pem_slice_iter(&pem) {
            let cert = cert.map_err(|e| bad("tls-ca", ca, e.to_string()))?;
            roots
                .add(cert)
                .map_err(|e| bad("tls-ca", ca, e.to_string()))?;
            found += 1;
        }
        if found == 0 {
            return Err(bad("tls-ca", ca, "no PEM certificate in the file".into()));
        }
        // The provider tonic's channels use with `tls-ring` (rustls marks
        // it deprecated for lacking post-quantum key exchange).
        #[allow(deprecated)]
        let provider = Arc::new(rustls::crypto::ring::default_provider());
        let builder = rustls::ClientConfig::builder_with_provider(provider)
            .with_safe_default_protocol_versions()
            .map_err(|e| EvalError::Config(format!("TLS: {e}")))?
            .with_root_certificates(roots);
        let mut config = match identity {
            None => builder.with_no_client_auth(),
            Some((cert, key)) => {
                let pem = read(cert, "tls-cert")?;
                let chain = CertificateDer::pem_slice_iter(&pem)
                    .collect::<Result<Vec<_>, _>>()
                    .map_err(|e| bad("tls-cert", cert, e.to_string()))?;
                if chain.is_empty() {
                    return Err(bad(
                        "tls-cert",
                        cert,
                        "no PEM certificate in the file".into(),
                    ));
                }
                let key_der = PrivateKeyDer::from_pem_slice(&read(key, "tls-key")?)
                    .map_err(|e| bad("tls-key", key, e.to_string()))?;
                builder
                    .with_client_auth_cert(chain, key_der)
                    .map_err(|e| bad("tls-cert", cert, e.to_string()))?
            }
        };
        config.alpn_protocols = vec![b"h2".to_vec()];
        Ok(Self {
            connector: tokio_rustls::TlsConnector::from(Arc::new(config)),
        })
    }

    /// Connect to `addr` verifying `domain`, and say why the worker refuses
    /// this client, if it does; `None` if the TLS session looks fine (the
    /// failure was something else) or nothing could be learnt in `timeout`.
    pub(crate) async fn diagnose(
        &self,
        addr: SocketAddr,
        domain: &str,
        timeout: Duration,
    ) -> Option<String> {
        let name = match ServerName::try_from(domain.to_string()) {
            Ok(n) => n,
            Err(e) => return Some(format!("`{domain}` is not a valid TLS name: {e}")),
        };
        let attempt = async {
            let tcp = tokio::net::TcpStream::connect(addr).await.ok()?;
            let mut tls = match self.connector.connect(name, tcp).await {
                Ok(s) => s,
                Err(e) => return Some(explain(&e)),
            };
            // The worker's verdict on our certificate is its first answer:
            // an alert if it refuses us, else HTTP/2 settings (or silence).
            let mut buf = [0u8; 64];
            match tls.read(&mut buf).await {
                Err(e) => Some(explain(&e)),
                Ok(_) => None,
            }
        };
        tokio::time::timeout(timeout, attempt).await.ok().flatten()
    }
}

/// An I/O error of the TLS session in words, with what to do about it.
fn explain(e: &std::io::Error) -> String {
    let inner = e.get_ref().and_then(|i| i.downcast_ref::<rustls::Error>());
    match inner {
        Some(rustls::Error::AlertReceived(AlertDescription::CertificateRequired)) => {
            "the worker requires a client certificate (mutual TLS): give --tls-cert and \
             --tls-key, signed by the CA of the worker's --client-ca"
                .to_string()
        }
        Some(rustls::Error::AlertReceived(alert @ (AlertDescription::UnknownCA
        | AlertDescription::BadCertificate
        | AlertDescription::CertificateUnknown
        | AlertDescription::UnsupportedCertificate
        | AlertDescription::CertificateExpired
        | AlertDescription::CertificateRevoked
        | AlertDescription::DecryptError))) => format!(
            "the worker rejected this master's client certificate (TLS alert {alert:?}): \
             is --tls-cert signed by the CA of the worker's --client-ca?"
        ),
        Some(rustls::Error::InvalidCertificate(c)) => format!(
            "the worker's certificate is not trusted: {c:?} (is it signed by the CA given to --tls-ca, for this host name?)"
        ),
        Some(rustls::Error::InvalidMessage(m)) => format!(
            "the worker does not speak TLS ({m:?}): is it started with --tls-cert and --tls-key?"
        ),
        Some(other) => format!("TLS: {other}"),
        None => format!("TLS: {e}"),
    }
}
