//! Where datasets and checkpoints live: a location ([`Dest`]: a local folder, or an object store
//! (`s3://`, `gs://`, `az://`, …) through the `object_store` crate) behind the shards crate's
//! `DatasetStore`, and redaction. Credentials come from the environment (the stores' usual
//! `AWS_*`, `GOOGLE_*`, `AZURE_*` variables) and never appear in locations, logs or errors.
//!
//! This crate owns locations, the object-store client and scrubbing secrets from what they
//! print. Generation writes shards through it, and the trainer's runs and the CLI's checkpoint
//! fetches reach stores through it. It must not know what the objects hold (shards,
//! manifests, checkpoints).

use lodestar_shards::{Created, DatasetStore, LocalDir};
use object_store::path::Path as ObjectPath;
use object_store::{ObjectStore, ObjectStoreExt, PutMode, PutOptions, PutPayload};
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{url}: {message}")]
    Url { url: String, message: String },
}

/// A dataset destination or source.
#[derive(Debug)]
pub enum Dest {
    Local(LocalDir),
    Object(ObjectDir),
}

impl Dest {
    /// A URL with a scheme (`s3://bucket/prefix`) is an object store, configured from the
    /// environment; anything else a local path.
    pub fn parse(location: &str) -> Result<Self, StoreError> {
        let env = std::env::vars()
            .filter(|(k, _)| ["AWS_", "GOOGLE_", "AZURE_", "OBJECT_STORE_"].iter().any(|p| k.starts_with(p)));
        Self::parse_with(location, env)
    }

    /// [`Dest::parse`] with the store's options given (`aws_endpoint`, `aws_allow_http`, …).
    pub fn parse_with(location: &str, options: impl IntoIterator<Item = (String, String)>) -> Result<Self, StoreError> {
        if !is_url(location) {
            return Ok(Self::Local(LocalDir(PathBuf::from(location))));
        }
        let options: Vec<(String, String)> = options.into_iter().collect();
        let secrets = secrets_of(location, &options);
        // A dependency's error text can quote the raw URL (object_store's does): scrub it too.
        let bad = |message: String| StoreError::Url { url: redact(location), message: scrub(&message, &secrets) };
        let url = url::Url::parse(location).map_err(|e| bad(e.to_string()))?;
        if url.scheme() == "file" {
            let path = url.to_file_path().map_err(|_| bad("not a local file path".into()))?;
            return Ok(Self::Local(LocalDir(path)));
        }
        let (store, prefix) = object_store::parse_url_opts(&url, options).map_err(|e| bad(e.to_string()))?;
        let runtime =
            tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(|e| bad(e.to_string()))?;
        Ok(Self::Object(ObjectDir { store: Arc::from(store), prefix, url: redact(location), runtime, secrets }))
    }

    pub fn store(&self) -> &dyn DatasetStore {
        match self {
            Self::Local(d) => d,
            Self::Object(o) => o,
        }
    }

    /// The store, shareable with a loader thread.
    pub fn into_shared(self) -> Arc<dyn DatasetStore + Send + Sync> {
        match self {
            Self::Local(d) => Arc::new(d),
            Self::Object(o) => Arc::new(o),
        }
    }

    /// The local folder, if this is one.
    pub fn local(&self) -> Option<&std::path::Path> {
        match self {
            Self::Local(d) => Some(&d.0),
            Self::Object(_) => None,
        }
    }
}

/// Whether a location names an object store (has a scheme) rather than a local path.
pub fn is_url(location: &str) -> bool {
    location.contains("://")
}

/// The location without credentials, query or fragment: safe to print.
pub fn redact(location: &str) -> String {
    match url::Url::parse(location) {
        Ok(mut u) => {
            let _ = u.set_username("");
            let _ = u.set_password(None);
            u.set_query(None);
            u.set_fragment(None);
            u.to_string().trim_end_matches('/').to_owned()
        }
        Err(_) => location.split('?').next().unwrap_or_default().to_owned(),
    }
}

/// Strings that must never be printed: a URL's user name, password and query values (raw and
/// percent-decoded), and the values of credential options (keys naming a secret, token,
/// password or key).
fn secrets_of(location: &str, options: &[(String, String)]) -> Vec<String> {
    let mut secrets = Vec::new();
    let mut push = |v: &str| {
        if v.len() >= 3 {
            secrets.push(v.to_owned());
            if let Ok(decoded) = percent_encoding::percent_decode_str(v).decode_utf8() {
                secrets.push(decoded.into_owned());
            }
        }
    };
    if let Ok(u) = url::Url::parse(location) {
        push(u.username());
        if let Some(p) = u.password() {
            push(p);
        }
        // Raw query values (each also percent-decoded by `push`).
        for part in u.query().unwrap_or_default().split('&') {
            push(part.split_once('=').map_or(part, |(_, v)| v));
        }
    }
    for (k, v) in options {
        let k = k.to_ascii_lowercase();
        if ["secret", "token", "password", "key", "sas", "signature", "credential"].iter().any(|w| k.contains(w)) {
            push(v);
        }
    }
    // Longest first, so a secret that contains another is replaced whole.
    secrets.sort_by(|a, b| b.len().cmp(&a.len()).then_with(|| a.cmp(b)));
    secrets.dedup();
    secrets
}

/// An S3 error answer's XML body (which object_store quotes whole, request ids and all) reduced
/// to its code and message: `…: 404 Not Found: NoSuchBucket (The specified bucket does not exist)`.
fn without_xml_body(text: &str) -> String {
    let Some(start) = text.find("<?xml").or_else(|| text.find("<Error>")) else { return text.to_owned() };
    let tag = |name: &str| {
        let open = format!("<{name}>");
        let from = text[start..].find(&open)? + start + open.len();
        let to = text[from..].find(&format!("</{name}>"))? + from;
        Some(text[from..to].trim().to_owned())
    };
    let head = text[..start].trim_end();
    match (tag("Code"), tag("Message")) {
        (Some(code), Some(message)) => format!("{head} {code} ({message})"),
        (Some(code), None) => format!("{head} {code}"),
        _ => text.to_owned(),
    }
}

/// `text` with every secret replaced by `***`.
pub fn scrub(text: &str, secrets: &[String]) -> String {
    secrets.iter().fold(text.to_owned(), |t, s| t.replace(s.as_str(), "***"))
}

/// Requests [`DatasetStore::read_many`] keeps in flight: enough to hide a round trip of tens of
/// milliseconds behind the reader's own work, few enough that the shards held at once stay small.
pub const READ_AHEAD: usize = 8;

/// A dataset folder in an object store. Calls block on a private runtime, so they must not be
/// made from inside another tokio runtime.
pub struct ObjectDir {
    store: Arc<dyn ObjectStore>,
    prefix: ObjectPath,
    url: String,
    runtime: tokio::runtime::Runtime,
    /// Scrubbed from every error this store returns.
    secrets: Vec<String>,
}

impl std::fmt::Debug for ObjectDir {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ObjectDir").field("url", &self.url).finish()
    }
}

impl ObjectDir {
    fn io(&self, e: object_store::Error) -> std::io::Error {
        std::io::Error::other(scrub(&without_xml_body(&e.to_string()), &self.secrets))
    }

    /// `name` under the prefix; a `/` in it separates folders.
    fn path(&self, name: &str) -> ObjectPath {
        name.split('/').filter(|p| !p.is_empty()).fold(self.prefix.clone(), |p, part| p.join(part))
    }

    async fn get(&self, name: &str) -> std::io::Result<Option<Vec<u8>>> {
        let got = match self.store.get(&self.path(name)).await {
            Ok(r) => r.bytes().await.map(Some),
            Err(object_store::Error::NotFound { .. }) => Ok(None),
            Err(e) => Err(e),
        };
        got.map(|b| b.map(|b| b.to_vec())).map_err(|e| self.io(e))
    }

    /// A name from the prefix, for an object's location.
    fn name_of(&self, location: &ObjectPath) -> Option<String> {
        let parts: Vec<String> = location.prefix_match(&self.prefix)?.map(|p| p.as_ref().to_owned()).collect();
        (!parts.is_empty()).then(|| parts.join("/"))
    }
}

impl DatasetStore for ObjectDir {
    fn locate(&self, name: &str) -> String {
        if name.is_empty() { self.url.clone() } else { format!("{}/{name}", self.url) }
    }

    fn names(&self) -> std::io::Result<Vec<String>> {
        let listing =
            self.runtime.block_on(self.store.list_with_delimiter(Some(&self.prefix))).map_err(|e| self.io(e))?;
        let mut names: Vec<String> =
            listing.objects.into_iter().filter_map(|o| o.location.filename().map(str::to_owned)).collect();
        names.sort();
        Ok(names)
    }

    fn read(&self, name: &str) -> std::io::Result<Option<Vec<u8>>> {
        self.runtime.block_on(self.get(name))
    }

    /// Up to [`READ_AHEAD`] requests in flight at once, answers in order.
    fn read_many(&self, names: &[String]) -> Vec<std::io::Result<Option<Vec<u8>>>> {
        use futures_util::StreamExt;
        let requests = futures_util::stream::iter(names).map(|n| self.get(n)).buffered(READ_AHEAD);
        self.runtime.block_on(requests.collect())
    }

    fn write(&self, name: &str, bytes: &[u8]) -> std::io::Result<()> {
        let payload = PutPayload::from(bytes.to_vec());
        self.runtime.block_on(self.store.put(&self.path(name), payload)).map(|_| ()).map_err(|e| self.io(e))
    }

    /// `PutMode::Create` (S3's `If-None-Match: *`): of two attempts at the same object, exactly
    /// one wins, and an object is never visible half-written.
    fn put_create(&self, name: &str, bytes: &[u8]) -> std::io::Result<Created> {
        let opts = PutOptions { mode: PutMode::Create, ..Default::default() };
        let payload = PutPayload::from(bytes.to_vec());
        match self.runtime.block_on(self.store.put_opts(&self.path(name), payload, opts)) {
            Ok(_) => Ok(Created::Created),
            Err(object_store::Error::AlreadyExists { .. }) => Ok(Created::AlreadyExists),
            Err(e) => Err(self.io(e)),
        }
    }

    fn list(&self, folder: &str) -> std::io::Result<Vec<String>> {
        use futures_util::TryStreamExt;
        let under = self.path(folder);
        let objects: Vec<object_store::ObjectMeta> =
            self.runtime.block_on(self.store.list(Some(&under)).try_collect()).map_err(|e| self.io(e))?;
        let mut names: Vec<String> = objects.iter().filter_map(|o| self.name_of(&o.location)).collect();
        names.sort();
        Ok(names)
    }

    fn delete(&self, name: &str) -> std::io::Result<()> {
        match self.runtime.block_on(self.store.delete(&self.path(name))) {
            Ok(()) | Err(object_store::Error::NotFound { .. }) => Ok(()),
            Err(e) => Err(self.io(e)),
        }
    }
}

impl lodestar_world::Classify for StoreError {
    fn kind(&self) -> lodestar_world::ErrorKind {
        lodestar_world::ErrorKind::BadInput
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_s3_error_body_is_reduced_to_its_code_and_message() {
        let raw = "Object at location x/s.mcap not found: Error performing PUT http://h/b/x/s.mcap in 5ms - \
                   Server returned non-2xx status code: 404 Not Found: <?xml version=\"1.0\" encoding=\"utf-8\"?>\n\
                   <Error><Code>NoSuchBucket</Code><Message>The specified bucket does not exist</Message>\
                   <BucketName>b</BucketName><RequestId>R123</RequestId><HostId>H456</HostId></Error>";
        let tidy = without_xml_body(raw);
        assert!(tidy.ends_with("404 Not Found: NoSuchBucket (The specified bucket does not exist)"), "{tidy}");
        assert!(!tidy.contains("R123") && !tidy.contains('<'), "{tidy}");
        assert_eq!(without_xml_body("plain text"), "plain text");
    }

    #[test]
    fn credentials_never_show() {
        assert_eq!(redact("s3://KEY:SECRET@bucket/data?token=abc"), "s3://bucket/data");
        assert!(matches!(Dest::parse("shards/x").unwrap(), Dest::Local(_)));
    }

    #[test]
    fn errors_from_the_store_crate_are_scrubbed() {
        // object_store's own message for an unknown scheme quotes the raw URL.
        for url in [
            "minio://AKIAEXAMPLE:SUPERSECRET@host/bucket/x",
            "s3://bucket/x?X-Amz-Signature=SIGNATURE123&token=TOKEN%2Babc",
            "az://account/container?sv=2022&sig=SASSIGNATURE",
        ] {
            let err = Dest::parse_with(url, [("aws_secret_access_key".to_owned(), "ENVSECRET".to_owned())]);
            let text = match err {
                Err(e) => e.to_string(),
                Ok(d) => format!("{:?} {}", d, d.store().locate("manifest.json")),
            };
            for secret in ["AKIAEXAMPLE", "SUPERSECRET", "SIGNATURE123", "TOKEN", "SASSIGNATURE", "ENVSECRET"] {
                assert!(!text.contains(secret), "{url}: {text}");
            }
        }
        let secrets = secrets_of("s3://alice:p%40ss@b/x?k=val1", &[]);
        assert_eq!(
            scrub("user alice, pass p%40ss or p@ss, value val1", &secrets),
            "user ***, pass *** or ***, value ***"
        );
    }
}
