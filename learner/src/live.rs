//! Which PPO actors are live, from their liveliness tokens
//! (`lpnav/<run>/alive/ppo-actor/<id>/<session>`), and which of them came
//! back: a token of an id seen before, from a session not seen before, is a
//! restarted actor, whichever order the new join and the old leave arrive in.
use lpnav_proto::keys::AliveHolder;
use std::collections::{BTreeMap, BTreeSet};

#[derive(Debug, Default, Clone)]
pub(crate) struct LiveActors {
    /// Per actor id, the sessions holding a token now.
    live: BTreeMap<String, BTreeSet<String>>,
    /// Per actor id, every session that ever held one.
    seen: BTreeMap<String, BTreeSet<String>>,
}

impl LiveActors {
    /// A token appeared. Returns the actor id when it is a restart: the id
    /// was held before by another session. A key that is not a token's
    /// (a peer of another key layout) is ignored.
    pub(crate) fn joined(&mut self, key: &str) -> Option<String> {
        let h = AliveHolder::from_key(key)?;
        self.live.entry(h.id.clone()).or_default().insert(h.session.clone());
        let sessions = self.seen.entry(h.id.clone()).or_default();
        let restart = !sessions.is_empty() && !sessions.contains(&h.session);
        sessions.insert(h.session);
        restart.then_some(h.id)
    }

    /// A token went away. Returns the actor id when no session of it is
    /// left (the actor is gone, for now).
    pub(crate) fn left(&mut self, key: &str) -> Option<String> {
        let h = AliveHolder::from_key(key)?;
        let sessions = self.live.get_mut(&h.id)?;
        if !sessions.remove(&h.session) {
            return None;
        }
        if sessions.is_empty() {
            self.live.remove(&h.id);
            return Some(h.id);
        }
        None
    }

    pub(crate) fn len(&self) -> usize {
        self.live.len()
    }

    pub(crate) fn contains(&self, id: &str) -> bool {
        self.live.contains_key(id)
    }

    /// Ids of the live actors, sorted.
    pub(crate) fn ids(&self) -> impl Iterator<Item = &String> {
        self.live.keys()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(id: &str, session: &str) -> String {
        format!("lpnav/r/alive/ppo-actor/{id}/{session}")
    }

    #[test]
    fn a_restart_counts_once_whether_the_old_token_leaves_before_or_after() {
        let mut live = LiveActors::default();
        assert_eq!(live.joined(&key("a", "s1")), None);
        assert_eq!(live.joined(&key("b", "t1")), None);
        // a: leave, then the new session joins.
        assert_eq!(live.left(&key("a", "s1")), Some("a".into()));
        assert!(!live.contains("a"));
        assert_eq!(live.joined(&key("a", "s2")), Some("a".into()));
        // b: the new session joins first, then the old leaves: still live.
        assert_eq!(live.joined(&key("b", "t2")), Some("b".into()));
        assert_eq!(live.left(&key("b", "t1")), None);
        assert!(live.contains("b"));
        assert_eq!(live.len(), 2);
        // The watcher's history repeats a join already seen: no restart.
        assert_eq!(live.joined(&key("b", "t2")), None);
        // A leave of a session never seen, and a key of another layout.
        assert_eq!(live.left(&key("c", "u1")), None);
        assert_eq!(live.joined("lpnav/r/alive/ppo-actor"), None);
        assert_eq!(live.ids().cloned().collect::<Vec<_>>(), vec!["a".to_string(), "b".to_string()]);
    }
}
