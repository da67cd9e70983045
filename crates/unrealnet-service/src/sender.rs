//! Who brought a robot's first message: admission is per source as well as
//! per robot id (`limits.max_robots_per_source`), so that one caller cannot
//! take every robot slot with made-up ids.

use std::fmt;
use std::net::IpAddr;

/// The sender of a message that may create a robot's slot.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Sender {
    /// A gRPC or HTTP caller with a token (`[auth]` on): the tokens-file
    /// entry's `name`.
    Token(String),
    /// A gRPC or HTTP caller without auth: its peer address.
    Peer(IpAddr),
    /// Zenoh peers that need not authenticate (auth off, or
    /// `zenoh.allow_anonymous`): one source, as Zenoh does not tell a
    /// subscriber who sent a sample.
    ZenohAnonymous,
    /// Zenoh peers that authenticated, each held by access control to its
    /// entry's robots (the service's generated ACL or a router's): their
    /// scope bounds what they can create, so no cap here.
    ZenohAuthenticated,
    /// The process itself: checkpoints restored, tools, tests.
    Local,
}

impl Sender {
    /// Whether `limits.max_robots_per_source` applies.
    pub fn capped(&self) -> bool {
        !matches!(self, Sender::ZenohAuthenticated | Sender::Local)
    }

    /// The Zenoh source of a session: anonymous unless its peers
    /// authenticate (`authenticated`).
    pub fn zenoh(authenticated: bool) -> Self {
        if authenticated {
            Sender::ZenohAuthenticated
        } else {
            Sender::ZenohAnonymous
        }
    }
}

impl fmt::Display for Sender {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Sender::Token(name) => write!(f, "token `{name}`"),
            Sender::Peer(ip) => write!(f, "peer {ip}"),
            Sender::ZenohAnonymous => f.write_str("anonymous Zenoh peers"),
            Sender::ZenohAuthenticated => f.write_str("authenticated Zenoh peers"),
            Sender::Local => f.write_str("the service"),
        }
    }
}
