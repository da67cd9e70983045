//! Authentication and authorisation of the gRPC and HTTP front-ends: bearer
//! tokens with roles.
//!
//! The `[auth]` section ([`AuthConfig`]) names a tokens file (TOML) that
//! holds only the SHA-256 of each token, never the token:
//!
//! ```toml
//! [[tokens]]
//! name = "fleet-a"                 # shown in logs and refusals
//! sha256 = "9f86d0...0f00a08"      # hex SHA-256 of the token (`unrealnet token hash`)
//! role = "robot"                   # robot | planner | admin
//! robots = ["fleet-a-*", "spot-7"] # robot role only: ids or globs (`*`)
//! ```
//!
//! The table is loaded once, when the service starts ([`Gate::from_config`]);
//! a request's token is hashed on the stack and compared with every entry in
//! constant time, so checking a request allocates nothing when it passes.
//!
//! [`authorize`] is the one rule both front-ends apply:
//!
//! | role | may |
//! |---|---|
//! | `robot` | ingest for, and read the maps and cost maps of, the robots its `robots` match; model info |
//! | `planner` | everything but ingestion: predict, traversability (inline or any robot's maps), fused maps, cost-map streams, the robot list, model info |
//! | `admin` | everything |
//!
//! No or an unknown token is [`Error::Unauthenticated`] (gRPC
//! UNAUTHENTICATED, HTTP 401); a known token whose role or scope does not
//! allow the call is [`Error::PermissionDenied`] (PERMISSION_DENIED, 403).
//! Messages name the token's `name`, never the token.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// The environment variable that overrides `auth.tokens_file`.
pub const ENV_TOKENS_FILE: &str = "UNREALNET_AUTH_TOKENS_FILE";
/// The environment variable that overrides `auth.enabled`.
pub const ENV_ENABLED: &str = "UNREALNET_AUTH_ENABLED";

/// The `[auth]` section.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct AuthConfig {
    /// Require a bearer token on gRPC and HTTP (off by default: the default
    /// addresses are loopback; the deploy profiles turn it on).
    pub enabled: bool,
    /// The tokens file (TOML, `[[tokens]]` entries of `name`, `sha256`,
    /// `role`, `robots`); `""`: none. Needed when `enabled`.
    #[serde(with = "opt_path")]
    pub tokens_file: Option<PathBuf>,
}

impl AuthConfig {
    /// Checks the section, reading and checking the tokens file when auth
    /// is on (part of `Config::validate`).
    pub fn validate(&self) -> Result<()> {
        self.load().map(|_| ())
    }

    /// The token table when auth is on (`None` when off).
    pub fn load(&self) -> Result<Option<TokenTable>> {
        if !self.enabled {
            return Ok(None);
        }
        let Some(path) = &self.tokens_file else {
            return Err(Error::invalid(
                "auth.tokens_file",
                format!(
                    "auth.enabled is true but no tokens file is named (set auth.tokens_file or {ENV_TOKENS_FILE})"
                ),
            ));
        };
        TokenTable::load(path).map(Some)
    }
}

/// `Option<PathBuf>` as a TOML string, `""` for `None` (so `unrealnet
/// config defaults` lists the key and a deploy file can set it empty).
pub(crate) mod opt_path {
    use serde::{Deserialize, Deserializer, Serializer};
    use std::path::PathBuf;

    pub fn serialize<S: Serializer>(v: &Option<PathBuf>, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(
            &v.as_deref()
                .map(|p| p.to_string_lossy())
                .unwrap_or_default(),
        )
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<PathBuf>, D::Error> {
        let s = String::deserialize(d)?;
        Ok((!s.is_empty()).then(|| PathBuf::from(s)))
    }
}

/// A token's role.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// A robot: ingests for, and reads, the robots of its scope.
    Robot,
    /// A planner: queries and reads, never ingests.
    Planner,
    /// Everything.
    Admin,
}

impl Role {
    /// The name used in the tokens file.
    pub fn name(self) -> &'static str {
        match self {
            Role::Robot => "robot",
            Role::Planner => "planner",
            Role::Admin => "admin",
        }
    }
}

/// Who made a request: a token's entry (no secret in it).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Principal {
    /// The entry's `name`.
    pub name: String,
    /// Its role.
    pub role: Role,
    /// Robot ids or globs (`*` matches any run of characters); robot role only.
    pub robots: Vec<String>,
}

impl Principal {
    /// Whether `robot` is in this principal's robot scope.
    pub fn covers(&self, robot: &str) -> bool {
        self.robots.iter().any(|p| glob_match(p, robot))
    }
}

/// What a request wants to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action<'a> {
    /// Send a robot's clouds or poses (changes its map).
    Ingest(&'a str),
    /// Read one robot's fused or latest map, its cost maps or pictures, or
    /// subscribe to its cost maps.
    ReadRobot(&'a str),
    /// Work tied to no robot: predict a cloud, traversability of an inline map.
    Compute,
    /// List every robot and its counters.
    ListRobots,
    /// The model's metadata.
    ModelInfo,
    /// Anything else (routes without a rule of their own): admin only.
    Other,
}

impl Action<'_> {
    fn describe(&self) -> String {
        match self {
            Action::Ingest(r) => format!("ingest for robot `{r}`"),
            Action::ReadRobot(r) => format!("read robot `{r}`"),
            Action::Compute => "run predictions or inline-map queries".into(),
            Action::ListRobots => "list robots".into(),
            Action::ModelInfo => "read the model info".into(),
            Action::Other => "use this call (admin only)".into(),
        }
    }
}

/// The one rule (see the module's table): may `p` do `a`?
pub fn authorize(p: &Principal, a: Action<'_>) -> Result<()> {
    let allowed = match (p.role, a) {
        (Role::Admin, _) => true,
        (Role::Planner, Action::Ingest(_) | Action::Other) => false,
        (Role::Planner, _) => true,
        (Role::Robot, Action::Ingest(r) | Action::ReadRobot(r)) => p.covers(r),
        (Role::Robot, Action::ModelInfo) => true,
        (Role::Robot, _) => false,
    };
    if allowed {
        return Ok(());
    }
    let scope = if p.role == Role::Robot {
        format!(" for robots {}", p.robots.join(", "))
    } else {
        String::new()
    };
    Err(Error::PermissionDenied {
        what: format!(
            "token `{}` (role {}{scope}) may not {}",
            p.name,
            p.role.name(),
            a.describe()
        ),
    })
}

/// `*` matches any run of characters (none included); everything else
/// matches itself.
pub fn glob_match(pattern: &str, s: &str) -> bool {
    let (p, s) = (pattern.as_bytes(), s.as_bytes());
    let (mut pi, mut si) = (0, 0);
    let mut star: Option<(usize, usize)> = None;
    while si < s.len() {
        if pi < p.len() && p[pi] == b'*' {
            star = Some((pi, si));
            pi += 1;
        } else if pi < p.len() && p[pi] == s[si] {
            pi += 1;
            si += 1;
        } else if let Some((sp, ss)) = star {
            pi = sp + 1;
            si = ss + 1;
            star = Some((sp, ss + 1));
        } else {
            return false;
        }
    }
    p[pi..].iter().all(|&c| c == b'*')
}

/// One entry of the tokens file, as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EntryFile {
    name: String,
    sha256: String,
    role: String,
    #[serde(default)]
    robots: Vec<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TokensFile {
    #[serde(default)]
    tokens: Vec<EntryFile>,
}

/// The loaded tokens: each entry's SHA-256 and principal.
#[derive(Debug, Clone)]
pub struct TokenTable {
    entries: Vec<([u8; 32], Principal)>,
}

fn parse_hex32(s: &str) -> Option<[u8; 32]> {
    let b = s.as_bytes();
    if b.len() != 64 {
        return None;
    }
    let nib = |c: u8| (c as char).to_digit(16).map(|d| d as u8);
    let mut out = [0u8; 32];
    for (i, o) in out.iter_mut().enumerate() {
        *o = nib(b[2 * i])? << 4 | nib(b[2 * i + 1])?;
    }
    Some(out)
}

/// Equality of two hashes in time independent of where they differ.
fn ct_eq(a: &[u8; 32], b: &[u8; 32]) -> bool {
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl TokenTable {
    /// Reads and checks a tokens file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            Error::invalid(
                "auth.tokens_file",
                format!("cannot read {}: {e}", path.display()),
            )
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses and checks the text of a tokens file (`origin` names it in
    /// errors).
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let file: TokensFile = toml::from_str(text).map_err(|e| {
            Error::invalid(
                "auth.tokens_file",
                format!(
                    "{origin} is not a tokens file ([[tokens]] entries of name, sha256, role, robots): {}",
                    e.message()
                ),
            )
        })?;
        if file.tokens.is_empty() {
            return Err(Error::invalid(
                "auth.tokens_file",
                format!("{origin} lists no [[tokens]]: nobody could call the service"),
            ));
        }
        let mut entries: Vec<([u8; 32], Principal)> = Vec::with_capacity(file.tokens.len());
        for (i, t) in file.tokens.into_iter().enumerate() {
            let field = |f: &str| format!("auth.tokens_file {origin}: tokens[{i}].{f}");
            if t.name.trim().is_empty() {
                return Err(Error::invalid(field("name"), "must not be empty"));
            }
            let hash = parse_hex32(&t.sha256).ok_or_else(|| {
                Error::invalid(
                    field("sha256"),
                    format!(
                        "token `{}`: needs 64 hex digits (the token's SHA-256: `unrealnet token hash`), got {} characters",
                        t.name,
                        t.sha256.len()
                    ),
                )
            })?;
            let role = match t.role.as_str() {
                "robot" => Role::Robot,
                "planner" => Role::Planner,
                "admin" => Role::Admin,
                r => {
                    return Err(Error::invalid(
                        field("role"),
                        format!(
                            "token `{}`: unknown role `{r}` (robot, planner or admin)",
                            t.name
                        ),
                    ));
                }
            };
            match role {
                Role::Robot if t.robots.is_empty() => {
                    return Err(Error::invalid(
                        field("robots"),
                        format!(
                            "token `{}`: a robot token needs the robot ids or globs it may ingest for",
                            t.name
                        ),
                    ));
                }
                Role::Planner | Role::Admin if !t.robots.is_empty() => {
                    return Err(Error::invalid(
                        field("robots"),
                        format!(
                            "token `{}`: robots applies to the robot role only ({} tokens are not scoped)",
                            t.name, t.role
                        ),
                    ));
                }
                _ => {}
            }
            for p in &t.robots {
                let ok = !p.is_empty()
                    && p.len() <= 64
                    && p.bytes()
                        .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'*');
                if !ok {
                    return Err(Error::invalid(
                        field("robots"),
                        format!(
                            "token `{}`: `{p}` is not a robot id or glob (A-Z, a-z, 0-9, `_`, `-`, `*`)",
                            t.name
                        ),
                    ));
                }
            }
            if let Some((_, other)) = entries.iter().find(|(h, _)| *h == hash) {
                return Err(Error::invalid(
                    field("sha256"),
                    format!(
                        "token `{}` has the same hash as `{}`: one token, two entries",
                        t.name, other.name
                    ),
                ));
            }
            entries.push((
                hash,
                Principal {
                    name: t.name,
                    role,
                    robots: t.robots,
                },
            ));
        }
        Ok(TokenTable { entries })
    }

    /// The entry whose hash is `token`'s; every entry is compared, in
    /// constant time.
    pub fn lookup(&self, token: &str) -> Option<&Principal> {
        let h: [u8; 32] = Sha256::digest(token.as_bytes()).into();
        let mut found = None;
        for (eh, p) in &self.entries {
            if ct_eq(eh, &h) {
                found = Some(p);
            }
        }
        found
    }

    /// The entries' principals, in the file's order.
    pub fn principals(&self) -> impl Iterator<Item = &Principal> {
        self.entries.iter().map(|(_, p)| p)
    }

    /// How many entries.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether there are none (never, once loaded).
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

/// The token out of an `authorization` value `Bearer <token>`.
fn bearer(value: &str) -> Result<&str> {
    let (scheme, token) = value.trim().split_once(' ').unwrap_or((value, ""));
    let token = token.trim();
    if !scheme.eq_ignore_ascii_case("bearer") || token.is_empty() {
        return Err(Error::Unauthenticated {
            what: "the authorization value is not `Bearer <token>`".into(),
        });
    }
    Ok(token)
}

/// The front-ends' gate: off (every call passes), or a token table.
#[derive(Debug, Clone, Default)]
pub struct Gate {
    table: Option<TokenTable>,
}

impl Gate {
    /// The loaded tokens' principals (none with auth off).
    pub fn principals(&self) -> Vec<Principal> {
        self.table
            .iter()
            .flat_map(|t| t.principals().cloned())
            .collect()
    }

    /// No authentication: every call is allowed.
    pub fn off() -> Self {
        Gate { table: None }
    }

    /// A gate over a loaded table.
    pub fn with_table(table: TokenTable) -> Self {
        Gate { table: Some(table) }
    }

    /// The gate `cfg` asks for (loads the tokens file when auth is on).
    pub fn from_config(cfg: &AuthConfig) -> Result<Self> {
        Ok(Gate { table: cfg.load()? })
    }

    /// Whether tokens are required.
    pub fn enabled(&self) -> bool {
        self.table.is_some()
    }

    /// Who presented `authorization` (an `authorization` header or metadata
    /// value, `Bearer <token>`) or `access_token` (a bare token, e.g. from a
    /// URL's query). `None` when auth is off.
    pub fn authenticate(
        &self,
        authorization: Option<&str>,
        access_token: Option<&str>,
    ) -> Result<Option<&Principal>> {
        let Some(table) = &self.table else {
            return Ok(None);
        };
        let token = match (authorization, access_token) {
            (Some(v), _) => bearer(v)?,
            (None, Some(t)) if !t.is_empty() => t,
            _ => {
                return Err(Error::Unauthenticated {
                    what: "no bearer token (send `authorization: Bearer <token>`)".into(),
                });
            }
        };
        table
            .lookup(token)
            .map(Some)
            .ok_or_else(|| Error::Unauthenticated {
                what: "the bearer token is not one of the service's tokens".into(),
            })
    }

    /// Authenticates and authorises one call (see [`authorize`]); passes
    /// everything when auth is off.
    pub fn check(
        &self,
        authorization: Option<&str>,
        access_token: Option<&str>,
        action: Action<'_>,
    ) -> Result<()> {
        match self.authenticate(authorization, access_token)? {
            Some(p) => authorize(p, action),
            None => Ok(()),
        }
    }
}

/// The hex SHA-256 of a token, as the tokens file holds it.
pub fn token_sha256_hex(token: &str) -> String {
    crate::util::sha256_hex(token.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(name: &str, token: &str, role: &str, robots: &str) -> String {
        format!(
            "[[tokens]]\nname = \"{name}\"\nsha256 = \"{}\"\nrole = \"{role}\"\n{robots}\n",
            token_sha256_hex(token)
        )
    }

    #[test]
    fn globs() {
        assert!(glob_match("fleet-a-*", "fleet-a-01"));
        assert!(glob_match("fleet-a-*", "fleet-a-"));
        assert!(!glob_match("fleet-a-*", "fleet-b-01"));
        assert!(glob_match("*", "x"));
        assert!(glob_match("a*c*e", "abcde"));
        assert!(!glob_match("a*c*e", "abcdf"));
        assert!(glob_match("spot", "spot") && !glob_match("spot", "spot2"));
    }

    #[test]
    fn roles_and_scopes() {
        let text = entry("a", "tok-a", "robot", "robots = [\"a\", \"fleet-*\"]")
            + &entry("p", "tok-p", "planner", "")
            + &entry("adm", "tok-adm", "admin", "");
        let gate = Gate::with_table(TokenTable::parse(&text, "t").unwrap());
        let chk = |auth: Option<&str>, a| gate.check(auth, None, a);
        assert!(matches!(
            chk(None, Action::ModelInfo),
            Err(Error::Unauthenticated { .. })
        ));
        assert!(matches!(
            chk(Some("Bearer nope"), Action::ModelInfo),
            Err(Error::Unauthenticated { .. })
        ));
        assert!(matches!(
            chk(Some("tok-a"), Action::ModelInfo),
            Err(Error::Unauthenticated { .. })
        ));
        chk(Some("Bearer tok-a"), Action::Ingest("a")).unwrap();
        chk(Some("bearer  tok-a"), Action::Ingest("fleet-7")).unwrap();
        let e = chk(Some("Bearer tok-a"), Action::Ingest("b")).unwrap_err();
        assert!(matches!(e, Error::PermissionDenied { .. }), "{e}");
        assert!(!e.to_string().contains("tok-a"), "{e}");
        assert!(chk(Some("Bearer tok-a"), Action::ListRobots).is_err());
        assert!(chk(Some("Bearer tok-a"), Action::Compute).is_err());
        assert!(chk(Some("Bearer tok-p"), Action::Ingest("a")).is_err());
        chk(Some("Bearer tok-p"), Action::ReadRobot("b")).unwrap();
        chk(Some("Bearer tok-p"), Action::Compute).unwrap();
        assert!(chk(Some("Bearer tok-p"), Action::Other).is_err());
        chk(Some("Bearer tok-adm"), Action::Ingest("z")).unwrap();
        chk(Some("Bearer tok-adm"), Action::Other).unwrap();
        gate.check(None, Some("tok-p"), Action::ListRobots).unwrap();
        Gate::off().check(None, None, Action::Other).unwrap();
    }

    #[test]
    fn bad_files_name_the_field() {
        let err = |text: &str| TokenTable::parse(text, "t.toml").unwrap_err().to_string();
        assert!(err("").contains("no [[tokens]]"));
        assert!(err("[[tokens]]\nname=\"x\"").contains("t.toml"));
        let e = err(&entry("x", "t", "god", ""));
        assert!(e.contains("tokens[0].role") && e.contains("god"), "{e}");
        let e = err(&entry("x", "t", "robot", ""));
        assert!(e.contains("tokens[0].robots"), "{e}");
        let e = err(&entry("x", "t", "planner", "robots = [\"a\"]"));
        assert!(e.contains("tokens[0].robots"), "{e}");
        let e = err(&entry("x", "t", "robot", "robots = [\"a/b\"]"));
        assert!(e.contains("tokens[0].robots"), "{e}");
        let e = err("[[tokens]]\nname=\"x\"\nsha256=\"abz\"\nrole=\"admin\"\n");
        assert!(e.contains("tokens[0].sha256"), "{e}");
        let e = err(&(entry("x", "t", "admin", "") + &entry("y", "t", "admin", "")));
        assert!(e.contains("tokens[1].sha256"), "{e}");
        let e = AuthConfig {
            enabled: true,
            tokens_file: None,
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.contains("auth.tokens_file"), "{e}");
        let e = AuthConfig {
            enabled: true,
            tokens_file: Some("/nonexistent/tokens.toml".into()),
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("auth.tokens_file") && e.contains("/nonexistent"),
            "{e}"
        );
        AuthConfig::default().validate().unwrap();
    }
}
