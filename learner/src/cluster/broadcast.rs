//! Policy broadcast: export, sign and publish every version (`policy/v/<v>`, the
//! `policy/latest` reply), and keep the last `max_policy_lag + 1` versions' inference so
//! the behaviour means of lagged chunks can be recomputed exactly.

use super::options::{zerr, ClusterError, PublishLog};
use crate::ppo::Ppo;
use crate::train::batch::action_std;
use broker::msg::{Outbox, Policy};
use broker::signing::{PolicySigner, UNSIGNED};
use broker::RunKeys;
use deploy::action::NUM_ACTIONS;
use deploy::policy::{write_atomic_bytes, Mlp, PolicyFile, PolicyMeta};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

/// The policy publisher of one learner incarnation.
pub struct Broadcaster {
    pub(crate) session: zenoh::Session,
    pub(crate) keys: RunKeys,
    pub(crate) outbox: Outbox,
    pub(crate) latest: Arc<Mutex<Option<Vec<u8>>>>,
    pub(crate) signer: Option<PolicySigner>,
    pub(crate) meta: PolicyMeta,
    pub(crate) ring: VecDeque<(u64, Mlp, [f32; NUM_ACTIONS])>,
    pub(crate) ring_len: usize,
    pub(crate) out: PathBuf,
    pub(crate) publish_times: Option<PublishLog>,
}

impl Broadcaster {
    /// The signature and signer key id of a policy file's bytes (`UNSIGNED` without a key).
    pub(crate) fn sign(&self, bytes: &[u8]) -> ([u8; 64], [u8; 32]) {
        match &self.signer {
            Some(s) => s.sign(bytes),
            None => UNSIGNED,
        }
    }

    /// Export, sign, publish `policy/v/<v>`, update `policy/latest`, remember it.
    pub(crate) fn publish(&mut self, ppo: &Ppo) -> Result<(PolicyFile, Policy), ClusterError> {
        let file = ppo.export_policy(self.meta.clone())?;
        let bytes = file.to_bytes()?;
        let std = action_std(ppo)?;
        let (signature, signer_key_id) = self.sign(&bytes);
        let policy = Policy {
            signature,
            signer_key_id,
            action_std: std.to_vec(),
            file: bytes,
        };
        let v = ppo.policy_version;
        let enc = self.outbox.encode_to_vec(v, &policy)?;
        *self.latest.lock().unwrap_or_else(|e| e.into_inner()) = Some(enc.clone());
        if let Some(t) = &self.publish_times {
            t.lock()
                .unwrap_or_else(|e| e.into_inner())
                .push((v, Instant::now()));
        }
        // The policy traffic class of `broker::session::policy_publisher` (a put per version
        // key instead of one declared publisher, since the key changes every version).
        self.session
            .put(self.keys.policy_version(v), enc)
            .congestion_control(CongestionControl::Block)
            .priority(Priority::DataHigh)
            .wait()
            .map_err(zerr)?;
        self.ring.push_back((v, Mlp::new(&file)?, std));
        while self.ring.len() > self.ring_len {
            self.ring.pop_front();
        }
        write_atomic_bytes(
            &self.out.join("published_version"),
            v.to_string().as_bytes(),
        )?;
        tracing::debug!(version = v, "policy published");
        Ok((file, policy))
    }
}
