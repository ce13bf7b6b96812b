//! Who holds which role: the claims (liveliness tokens) of every session.

use crate::{Claim, Members, Role, SessionId};
use std::collections::{BTreeMap, BTreeSet};

/// The sessions that claim each role, as their liveliness tokens say.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Membership {
    claims: BTreeMap<Role, BTreeSet<SessionId>>,
}

/// Why a run cannot be given its members.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MembershipError {
    /// Nobody claims these roles.
    #[error("not alive: {}", names(.0))]
    Missing(Vec<Role>),
    /// Two or more sessions claim one role.
    #[error("two processes claim {role}: sessions {} (stop all but one)", list(.sessions))]
    Contested {
        /// The role.
        role: Role,
        /// Every claimant.
        sessions: Vec<SessionId>,
    },
}

fn names(roles: &[Role]) -> String {
    roles
        .iter()
        .map(Role::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

fn list(sessions: &[SessionId]) -> String {
    sessions
        .iter()
        .map(SessionId::to_string)
        .collect::<Vec<_>>()
        .join(" and ")
}

impl Membership {
    /// A token appeared.
    pub fn claim(&mut self, claim: Claim) {
        self.claims
            .entry(claim.role)
            .or_default()
            .insert(claim.session);
    }

    /// A token disappeared.
    pub fn release(&mut self, claim: Claim) {
        if let Some(sessions) = self.claims.get_mut(&claim.role) {
            sessions.remove(&claim.session);
        }
    }

    /// Every session claiming `role`.
    pub fn claimants(&self, role: Role) -> impl Iterator<Item = SessionId> + '_ {
        self.claims.get(&role).into_iter().flatten().copied()
    }

    /// The one holder of every role of a run, or why there is none: a contested
    /// role first (it needs a person), then the missing ones.
    pub fn members(&self) -> Result<Members, MembershipError> {
        let mut missing = Vec::new();
        let mut holders = BTreeMap::new();
        for role in Role::ALL {
            let claimants: Vec<SessionId> = self.claimants(role).collect();
            match claimants.as_slice() {
                [] => missing.push(role),
                [one] => {
                    holders.insert(role, *one);
                }
                _ => {
                    return Err(MembershipError::Contested {
                        role,
                        sessions: claimants,
                    })
                }
            }
        }
        if !missing.is_empty() {
            return Err(MembershipError::Missing(missing));
        }
        let [plant, a1, a2, supervisor] = Role::ALL.map(|role| holders[&role]);
        Ok(Members {
            plant,
            agents: [a1, a2],
            supervisor,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::AgentId;

    fn claim(role: Role, session: u128) -> Claim {
        Claim {
            role,
            session: SessionId(session),
        }
    }

    fn full() -> Membership {
        let mut m = Membership::default();
        for (i, role) in Role::ALL.into_iter().enumerate() {
            m.claim(claim(role, i as u128 + 1));
        }
        m
    }

    #[test]
    fn one_claimant_per_role_makes_the_members() {
        let members = full().members().unwrap();
        assert_eq!(members.plant, SessionId(1));
        assert_eq!(members.agents, [SessionId(2), SessionId(3)]);
        assert_eq!(members.supervisor, SessionId(4));
    }

    #[test]
    fn a_second_claimant_is_named_with_the_first() {
        let mut m = full();
        m.claim(claim(Role::Agent(AgentId::One), 99));
        let error = m.members().unwrap_err();
        assert_eq!(
            error,
            MembershipError::Contested {
                role: Role::Agent(AgentId::One),
                sessions: vec![SessionId(2), SessionId(99)],
            }
        );
        let text = error.to_string();
        assert!(text.contains("agent 1"), "{text}");
        assert!(text.contains(&SessionId(99).to_string()), "{text}");
        // When the second one leaves, the run can have its members again.
        m.release(claim(Role::Agent(AgentId::One), 99));
        assert!(m.members().is_ok());
    }

    #[test]
    fn missing_roles_are_listed_and_a_repeated_claim_counts_once() {
        let mut m = Membership::default();
        m.claim(claim(Role::Plant, 1));
        m.claim(claim(Role::Plant, 1));
        let error = m.members().unwrap_err();
        assert_eq!(
            error,
            MembershipError::Missing(vec![
                Role::Agent(AgentId::One),
                Role::Agent(AgentId::Two),
                Role::Supervisor
            ])
        );
        // Releasing a claim nobody made is harmless.
        m.release(claim(Role::Supervisor, 5));
        assert_eq!(m.claimants(Role::Plant).count(), 1);
    }
}
