//! Bearer-token authentication as a tonic interceptor.

use subtle::ConstantTimeEq;
use tonic::{Request, Status};

/// Checks `authorization: Bearer <token>` against the configured token in
/// constant time (no early exit on the first differing byte). Without a
/// configured token every call passes.
#[derive(Clone, Default)]
pub struct TokenCheck {
    expected: Option<std::sync::Arc<Vec<u8>>>,
}

impl std::fmt::Debug for TokenCheck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TokenCheck")
            .field("enabled", &self.expected.is_some())
            .finish()
    }
}

impl TokenCheck {
    /// A check for `token` (`None`: no authentication).
    pub fn new(token: Option<&str>) -> Self {
        Self {
            expected: token.map(|t| std::sync::Arc::new(t.as_bytes().to_vec())),
        }
    }

    /// Whether a request carrying `header` (the raw `authorization` value)
    /// is let in.
    pub fn allows(&self, header: Option<&[u8]>) -> bool {
        let Some(expected) = &self.expected else {
            return true;
        };
        let Some(value) = header else {
            return false;
        };
        let Some(token) = value.strip_prefix(b"Bearer ") else {
            return false;
        };
        // `ct_eq` on slices of different lengths returns false without
        // comparing; the length of the token is not a secret worth hiding.
        token.ct_eq(expected.as_slice()).into()
    }
}

impl tonic::service::Interceptor for TokenCheck {
    fn call(&mut self, request: Request<()>) -> Result<Request<()>, Status> {
        let header = request
            .metadata()
            .get("authorization")
            .map(|v| v.as_bytes());
        if self.allows(header) {
            Ok(request)
        } else if header.is_none() {
            Err(Status::unauthenticated(
                "missing `authorization: Bearer <token>` metadata (give the master --token-file)",
            ))
        } else {
            Err(Status::unauthenticated("invalid token"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_token_configured_lets_everything_in() {
        let c = TokenCheck::new(None);
        assert!(c.allows(None));
        assert!(c.allows(Some(b"Bearer x")));
    }

    #[test]
    fn token_must_match_exactly_with_bearer_prefix() {
        let c = TokenCheck::new(Some("s3cret"));
        assert!(c.allows(Some(b"Bearer s3cret")));
        assert!(!c.allows(None));
        assert!(!c.allows(Some(b"s3cret")));
        assert!(!c.allows(Some(b"Bearer s3cre")));
        assert!(!c.allows(Some(b"Bearer s3cret2")));
        assert!(!c.allows(Some(b"Bearer S3cret")));
    }
}
