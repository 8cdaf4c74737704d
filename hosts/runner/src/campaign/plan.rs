//! Plans: what the campaign decides before it acts. A plan's inputs are one typed record,
//! [`PlanInputs`] (stored as JSON tagged by `function`), and [`PlanInputs::compute`] turns them
//! into the plan's picks: the run calls it to make a plan, `campaign verify` calls the same
//! function, through the planner component and natively, to recompute every stored plan.
//!
//! The campaign's own plans (round 0's and each evaluation's Sobol blocks, each arm's
//! collection plan: Alg. 2 for the Mulligan arms, states drawn from its model's diagnosed
//! failure map for the oracle, i.i.d. uniform states for the others) are made
//! here too, once each: a plan already stored for its round, arm and purpose is used as it is.

use std::collections::BTreeSet;

use mulligan_core::episode::EpisodePurpose;
use mulligan_core::rng::SplitMix64;
use mulligan_core::select::{Outcome, Pick as CorePick, PickReason, SelectConfig};
use mulligan_core::sobol::Purpose;
use mulligan_core::space::ResetSpace;
use mulligan_host::Planner;
use mulligan_store::store::{ArmId, Episode, NewPick, NewPlan, PickId, Plan, RoundId, Store};
use serde::{Deserialize, Serialize};
use serde_json::json;

use super::config::Method;
use super::run::Campaign;
use crate::Context;
use crate::{Failure, other};

/// The inputs of one planner run, as stored with its plan.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "function", rename_all = "snake_case", deny_unknown_fields)]
pub enum PlanInputs {
    /// A scrambled Sobol block (round 0's demonstrations, an evaluation).
    Sobol {
        /// The task's reset space.
        space: ResetSpace,
        /// The Sobol seed.
        seed: u32,
        /// Points skipped.
        skip: u32,
        /// Points drawn.
        count: u32,
        /// Picks per point (consecutive; an evaluation's draws per state), 1 when absent.
        #[serde(default = "one", skip_serializing_if = "is_one")]
        draws: u32,
    },
    /// I.i.d. uniform states (the non-Mulligan arms' collection).
    Uniform {
        /// The task's reset space.
        space: ResetSpace,
        /// The generator's seed.
        seed: u64,
        /// States drawn.
        count: u32,
    },
    /// States drawn from a diagnosed failure map (the `oracle-failures` arm's collection):
    /// `count` draws with replacement, each state with probability in proportion to its failures
    /// (uniform over the states when none failed).
    Oracle {
        /// The diagnosed states.
        states: Vec<Vec<f64>>,
        /// Each state's failures over the diagnosis's draws.
        failures: Vec<u32>,
        /// The diagnosis's draws per state.
        draws: u32,
        /// The generator's seed.
        seed: u64,
        /// States drawn.
        count: u32,
    },
    /// Alg. 2 (a Mulligan arm's collection).
    SelectInitialStates {
        /// The task's reset space.
        space: ResetSpace,
        /// The states the arm has collected at.
        collected: Vec<Vec<f64>>,
        /// This round's evaluation outcomes.
        evaluation: Vec<Outcome>,
        /// Earlier rounds' evaluation outcomes.
        history: Vec<Outcome>,
        /// Budget, promotion cap, candidates, seed, hardness bias.
        config: SelectConfig,
    },
}

impl PlanInputs {
    /// Whether the planner component computes this plan (Sobol, Alg. 2); uniform states are
    /// drawn by the runner itself.
    pub fn hosted(&self) -> bool {
        !matches!(self, PlanInputs::Uniform { .. } | PlanInputs::Oracle { .. })
    }

    /// The plan's picks: through the planner component when `planner` is given, else natively
    /// (`mulligan_core`). Either way the same picks, bit for bit.
    pub fn compute(&self, planner: Option<&mut Planner>) -> Result<Vec<NewPick>, Failure> {
        Ok(match (self, planner) {
            (PlanInputs::Sobol { space, seed, skip, count, draws }, Some(p)) => {
                indexed(p.sobol(space, *seed, *skip, *count).map_err(other)?, "sobol", *draws)
            }
            (PlanInputs::Sobol { space, seed, skip, count, draws }, None) => {
                indexed(mulligan_core::sobol::sobol(space, *seed, *skip, *count).map_err(other)?, "sobol", *draws)
            }
            (PlanInputs::Uniform { space, seed, count }, _) => uniform_states(space, *seed, *count)
                .into_iter()
                .map(|s| NewPick {
                    reason: "uniform".into(),
                    candidate_index: None,
                    evaluation_index: None,
                    initial_state: json!(s),
                })
                .collect(),
            (PlanInputs::Oracle { states, failures, seed, count, .. }, _) => {
                oracle_states(states, failures, *seed, *count)?
                    .into_iter()
                    .map(|s| NewPick {
                        reason: "oracle".into(),
                        candidate_index: None,
                        evaluation_index: None,
                        initial_state: json!(s),
                    })
                    .collect()
            }
            (PlanInputs::SelectInitialStates { space, collected, evaluation, history, config }, planner) => {
                let picks = match planner {
                    Some(p) => p.select_initial_states(space, collected, evaluation, history, config).map_err(other)?,
                    None => mulligan_core::select::select_initial_states(space, collected, evaluation, history, config)
                        .map_err(other)?,
                };
                picks.into_iter().map(new_pick).collect()
            }
        })
    }
}

/// `count` of `states` drawn with replacement in proportion to `failures` (uniformly when every
/// count is 0), from `seed`: integer weights, so the same draws on every machine.
fn oracle_states(states: &[Vec<f64>], failures: &[u32], seed: u64, count: u32) -> Result<Vec<Vec<f64>>, Failure> {
    if states.is_empty() || failures.len() != states.len() {
        return Err(Failure::other(format!(
            "an oracle plan needs one failure count per diagnosed state ({} states, {} counts)",
            states.len(),
            failures.len()
        )));
    }
    let total: u64 = failures.iter().map(|&f| u64::from(f)).sum();
    let mut rng = SplitMix64::new(seed);
    Ok((0..count)
        .map(|_| {
            let i = if total == 0 {
                rng.below(states.len() as u64) as usize
            } else {
                let mut r = rng.below(total);
                failures
                    .iter()
                    .position(|&f| {
                        let hit = r < u64::from(f);
                        r = r.saturating_sub(u64::from(f));
                        hit
                    })
                    .unwrap_or(states.len() - 1)
            };
            states[i].clone()
        })
        .collect())
}

/// A collection plan as it runs: its picks in order, each with the stored pick it runs under,
/// where every counterfactual demonstration the operator asked for is inserted after its pick
/// and the last coverage-fill pick still to run is dropped (the budget holds). The run and
/// `campaign verify` walk a plan through this one type.
pub(crate) struct AsRun {
    picks: Vec<(PickId, CorePick)>,
}

impl AsRun {
    /// The plan before any counterfactual demonstration.
    pub(crate) fn new(plan: &Plan) -> Result<Self, Failure> {
        let picks = plan
            .picks
            .iter()
            .map(|p| -> Result<_, Failure> {
                Ok((
                    p.id,
                    CorePick {
                        state: serde_json::from_value(p.pick.initial_state.clone())
                            .or_other(|| format!("plan {}: pick {}", plan.id.0, p.id.0))?,
                        // Uniform picks have no Alg. 2 reason; they are never dropped for a CF demonstration.
                        reason: PickReason::parse(&p.pick.reason).unwrap_or(PickReason::PromotedFailure),
                        evaluation_index: p.pick.evaluation_index.map(|i| i as u32),
                        candidate_index: p.pick.candidate_index.map(|i| i as u32),
                    },
                ))
            })
            .collect::<Result<_, _>>()?;
        Ok(Self { picks })
    }

    /// How many episodes the plan runs, as it stands.
    pub(crate) fn len(&self) -> usize {
        self.picks.len()
    }

    /// The `i`-th episode: the stored pick it runs under, what it is run for, its initial state.
    pub(crate) fn get(&self, i: usize) -> (PickId, EpisodePurpose, &[f64]) {
        let (id, p) = &self.picks[i];
        let purpose = if p.reason == PickReason::Counterfactual {
            EpisodePurpose::Counterfactual
        } else {
            EpisodePurpose::Collection
        };
        (*id, purpose, &p.state)
    }

    /// The operator asked for a counterfactual demonstration at episode `i`: Alg. 2's
    /// replacement, through the planner component when given, else natively. The pick ids
    /// stay with their picks; the demonstration runs under its source's id. An error (the
    /// replacement refused) leaves the plan as it was.
    pub(crate) fn counterfactual_at(&mut self, i: usize, planner: Option<&mut Planner>) -> Result<(), String> {
        let core: Vec<CorePick> = self.picks.iter().map(|(_, p)| p.clone()).collect();
        let at = u32::try_from(i).map_err(|e| e.to_string())?;
        let next = match planner {
            Some(p) => p.replace_with_counterfactual(&core, at).map_err(|e| e.to_string())?,
            None => mulligan_core::select::replace_with_counterfactual(&core, at).map_err(|e| e.to_string())?,
        };
        let mut ids: Vec<PickId> = self.picks.iter().map(|(id, _)| *id).collect();
        let dropped = (i + 1..self.picks.len()).rev().find(|&j| self.picks[j].1.reason == PickReason::CoverageFill);
        if let Some(j) = dropped {
            ids.remove(j);
        }
        ids.insert(i + 1, self.picks[i].0);
        self.picks = ids.into_iter().zip(next).collect();
        Ok(())
    }
}

/// The picks of `plan` at whose collection episode the operator asked for a counterfactual
/// demonstration, as the store shows it: a counterfactual episode begun under the pick, or a
/// finished collection episode whose recording holds the request (a run stopped after that
/// episode and before the demonstration began). The run, resuming, and `campaign verify` both
/// read the requests here.
pub(crate) fn counterfactuals_asked(
    store: &Store,
    episodes: &[Episode],
    plan: &Plan,
) -> Result<BTreeSet<PickId>, Failure> {
    let mut asked = BTreeSet::new();
    for e in episodes {
        let Some(pick) = e.pick.filter(|p| plan.picks.iter().any(|x| x.id == *p)) else { continue };
        let requested = match e.purpose {
            EpisodePurpose::Counterfactual => true,
            EpisodePurpose::Collection => match mulligan_store::dataset::recording(store, e).map_err(other)? {
                Some(recording) => recording.counterfactual_requested().map_err(other)?,
                None => false,
            },
            _ => false,
        };
        if requested {
            asked.insert(pick);
        }
    }
    Ok(asked)
}

/// Sobol points as picks, each with its index in the block.
fn one() -> u32 {
    1
}

fn is_one(v: &u32) -> bool {
    *v == 1
}

/// Picks at `states`, each `draws` times in a row, with the state's index as candidate index.
fn indexed(states: Vec<Vec<f64>>, reason: &str, draws: u32) -> Vec<NewPick> {
    states
        .into_iter()
        .enumerate()
        .flat_map(|(i, s)| {
            (0..draws).map(move |_| NewPick {
                reason: reason.into(),
                candidate_index: Some(i as u64),
                evaluation_index: None,
                initial_state: json!(s),
            })
        })
        .collect()
}

/// One of Alg. 2's picks as stored.
fn new_pick(p: CorePick) -> NewPick {
    NewPick {
        reason: p.reason.as_str().into(),
        candidate_index: p.candidate_index.map(u64::from),
        evaluation_index: p.evaluation_index.map(u64::from),
        initial_state: json!(p.state),
    }
}

/// `count` i.i.d. uniform states of `space` from `seed`.
pub fn uniform_states(space: &ResetSpace, seed: u64, count: u32) -> Vec<Vec<f64>> {
    let mut rng = SplitMix64::new(seed);
    (0..count).map(|_| space.dimensions().iter().map(|d| d.low + rng.next_f64() * (d.high - d.low)).collect()).collect()
}

impl Campaign<'_> {
    /// The newest plan of `round` for `arm` (`None` = shared) and `purpose`.
    pub(crate) fn find_plan(
        &self,
        round: RoundId,
        arm: Option<ArmId>,
        purpose: EpisodePurpose,
    ) -> Result<Option<Plan>, Failure> {
        Ok(self
            .store
            .plans(round)
            .map_err(other)?
            .into_iter()
            .filter(|p| p.arm == arm && p.purpose == purpose)
            .max_by_key(|p| p.id.0))
    }

    /// The initial states of a plan's picks, in order.
    pub(crate) fn states_of(plan: &Plan) -> Result<Vec<Vec<f64>>, Failure> {
        plan.picks
            .iter()
            .map(|p| serde_json::from_value(p.pick.initial_state.clone()).or_other(|| format!("plan {}", plan.id.0)))
            .collect()
    }

    /// The plan of `round`, `arm` and `purpose` if one is stored, else the one `inputs` make
    /// (stored before it is returned).
    fn plan(
        &mut self,
        round: RoundId,
        arm: Option<ArmId>,
        purpose: EpisodePurpose,
        inputs: impl FnOnce(&mut Self) -> Result<PlanInputs, Failure>,
    ) -> Result<Plan, Failure> {
        if let Some(p) = self.find_plan(round, arm, purpose)? {
            return Ok(p);
        }
        let inputs = inputs(self)?;
        let picks = inputs.compute(Some(&mut self.planner))?;
        let inputs = serde_json::to_value(&inputs).map_err(other)?;
        let id = self.store.add_plan(&NewPlan { round, arm, purpose, inputs, picks }).map_err(other)?.0;
        self.store.plan(id).map_err(other)
    }

    /// A Sobol block of `count` states from `seed` (round 0's demonstrations, an evaluation).
    pub(crate) fn sobol_plan(
        &mut self,
        round: RoundId,
        arm: Option<ArmId>,
        purpose: EpisodePurpose,
        seed: u32,
        count: u32,
        draws: u32,
    ) -> Result<Plan, Failure> {
        self.plan(round, arm, purpose, |c| {
            Ok(PlanInputs::Sobol { space: c.info.space.clone(), seed, skip: 0, count, draws })
        })
    }

    /// Alg. 1's analyze step for one arm: its collection plan for `round`. A Mulligan arm's
    /// comes from Alg. 2 over its collected states and its evaluation outcomes (this round's and
    /// the history); the others' are i.i.d. uniform states.
    pub(crate) fn collection_plan(
        &mut self,
        rid: RoundId,
        round: u32,
        arm: ArmId,
        method: Method,
        policy: &mut mulligan_learn::Policy,
        progress: &mut super::progress::Progress,
    ) -> Result<Plan, Failure> {
        self.plan(rid, Some(arm), EpisodePurpose::Collection, |c| {
            let m = c.config.budget;
            let space = c.info.space.clone();
            if method.oracle() {
                return c.oracle_inputs(round, arm, policy, progress);
            }
            if !method.mulligan_states() {
                let seed = u64::from(c.seed(Purpose::Uniform, round)?) ^ c.arm_key(arm);
                return Ok(PlanInputs::Uniform { space, seed, count: m });
            }
            let collected: Vec<Vec<f64>> = c
                .data_episodes(arm, round)?
                .iter()
                .filter(|e| e.purpose != EpisodePurpose::Evaluation)
                .map(|e| serde_json::from_value(e.initial_state.clone()).map_err(other))
                .collect::<Result<_, _>>()?;
            let (evaluation, history) = c.evaluation_outcomes(arm, round)?;
            let config = SelectConfig {
                budget: m,
                promotion_cap: c.config.promotion_cap,
                candidates: c.config.candidates,
                seed: c.seed(Purpose::Candidates, round)?,
                hardness_bias: method.hardness_bias(c.config.hardness_bias),
                ..SelectConfig::default()
            };
            Ok(PlanInputs::SelectInitialStates { space, collected, evaluation, history, config })
        })
    }
}

impl Campaign<'_> {
    /// The oracle's plan inputs for `round`: its model (`policy`) diagnosed hands off on
    /// `[oracle]`'s Sobol states and draws (a block of its own; nothing recorded), and the
    /// failures found.
    fn oracle_inputs(
        &mut self,
        round: u32,
        arm: ArmId,
        policy: &mut mulligan_learn::Policy,
        progress: &mut super::progress::Progress,
    ) -> Result<PlanInputs, Failure> {
        let oracle = self.config.oracle.unwrap_or_default();
        progress.phase(round, "oracle diagnosis", (oracle.states * oracle.draws) as usize);
        // Natively: the planner component derives the WIT's purposes only (the same function).
        let sobol =
            mulligan_core::sobol::derive_seed(self.config.seed, Purpose::Other(super::run::salt::ORACLE), round)
                .map_err(other)?;
        let states = mulligan_core::sobol::sobol(&self.info.space, sobol, 0, oracle.states).map_err(other)?;
        let (campaign_seed, arm_key) = (self.config.seed, self.arm_key(arm));
        let episode_seed = |position| {
            super::run::salt::episode(campaign_seed, arm_key, round, position, super::run::salt::DIAGNOSIS_EPISODES)
        };
        let sim = super::diagnose::Sim {
            robots: &mut self.robots,
            task: &mut self.task,
            config: &self.config,
            info: &self.info,
        };
        let mut successes = 0;
        let outcomes = sim.run_states(policy, &states, oracle.draws, episode_seed, |_, now| {
            progress.unrecorded(now > successes);
            successes = now;
        })?;
        let failures = outcomes.iter().map(super::diagnose::StateOutcomes::failures).collect();
        let seed = u64::from(self.seed(Purpose::Uniform, round)?) ^ arm_key;
        Ok(PlanInputs::Oracle { states, failures, draws: oracle.draws, seed, count: self.config.budget })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The stored form is the one plans were stored in before this type (`json!` with a
    /// `function` key), so existing campaigns still verify and resume.
    #[test]
    fn inputs_are_stored_tagged_by_function() {
        let space: ResetSpace = serde_json::from_value(json!({"dimensions": [
            {"name": "x", "unit": "m", "low": 0.0, "high": 1.0, "periodic": false}
        ]}))
        .unwrap();
        let sobol = PlanInputs::Sobol { space: space.clone(), seed: 7, skip: 0, count: 4, draws: 1 };
        let stored = json!({ "function": "sobol", "space": space, "seed": 7, "skip": 0, "count": 4 });
        assert_eq!(serde_json::to_value(&sobol).unwrap(), stored);
        assert_eq!(serde_json::from_value::<PlanInputs>(stored).unwrap(), sobol);
        let uniform = json!({ "function": "uniform", "space": space, "seed": 9, "count": 2 });
        let read: PlanInputs = serde_json::from_value(uniform.clone()).unwrap();
        assert_eq!(serde_json::to_value(&read).unwrap(), uniform);
        assert!(!read.hosted());
        assert_eq!(read.compute(None).unwrap().len(), 2);
        let unknown = json!({ "function": "sobel", "space": space, "seed": 7, "skip": 0, "count": 4 });
        assert!(serde_json::from_value::<PlanInputs>(unknown).is_err());
    }

    /// The oracle's draws: only states that failed, in proportion to their failures, the same
    /// for a seed; uniform when none failed; one count per state.
    #[test]
    fn the_oracle_draws_states_in_proportion_to_their_failures() {
        let states: Vec<Vec<f64>> = (0..4).map(|i| vec![f64::from(i)]).collect();
        let inputs = |failures: Vec<u32>, count| PlanInputs::Oracle {
            states: states.clone(),
            failures,
            draws: 4,
            seed: 11,
            count,
        };
        let drawn = |p: &PlanInputs| -> Vec<usize> {
            p.compute(None).unwrap().iter().map(|n| n.initial_state[0].as_f64().unwrap() as usize).collect()
        };
        let oracle = inputs(vec![0, 3, 0, 1], 4000);
        assert!(!oracle.hosted());
        let picks = drawn(&oracle);
        assert_eq!(picks, drawn(&oracle), "the same draws for a seed");
        let count = |i| picks.iter().filter(|&&p| p == i).count();
        assert_eq!((count(0), count(2)), (0, 0), "a state that never failed is never drawn");
        assert!((2850..3150).contains(&count(1)), "3 of every 4 draws: {}", count(1));
        let uniform = drawn(&inputs(vec![0; 4], 4000));
        assert!((0..4).all(|i| uniform.iter().filter(|&&p| p == i).count() > 850), "none failed: uniform");
        assert!(inputs(vec![1, 2], 3).compute(None).is_err(), "one count per state");
        let stored = serde_json::to_value(&oracle).unwrap();
        assert_eq!(stored["function"], "oracle");
        assert_eq!(serde_json::from_value::<PlanInputs>(stored).unwrap(), oracle);
    }
}
