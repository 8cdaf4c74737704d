//! The campaign configuration (`campaign.toml`): the task and robot, the arms, Alg. 1's sizes
//! (rounds R, budget M, evaluation size K, promotion cap m_f, candidates C), the policy and
//! training settings, and the seed. Every field is checked with an error naming it; the
//! embedded default is a small SQUARE-BROAD campaign that runs in minutes on two cores.

use serde::{Deserialize, Serialize};

/// The embedded default configuration (what `mulligan campaign run` uses without `--config`).
pub const DEFAULT: &str = include_str!("default.toml");

/// One method under comparison (Sec. 4 of the paper).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Method {
    /// HG-DAgger: BC actor, i.i.d. uniform initial states, operator corrections.
    #[serde(rename = "hg-dagger")]
    HgDagger,
    /// HG-DAgger with Mulligan's initial states (Alg. 2) and counterfactual demos.
    #[serde(rename = "hg-dagger+mulligan")]
    HgDaggerMulligan,
    /// HiL-IDQL: BC actor reranked by an IQL critic (best-of-N), uniform initial states.
    #[serde(rename = "hil-idql")]
    HilIdql,
    /// HiL-IDQL with Mulligan's initial states and counterfactual demos.
    #[serde(rename = "hil-idql+mulligan")]
    HilIdqlMulligan,
    /// Autonomous self-imitation: no operator; BC on the demonstrations and every one of its
    /// own rollouts, uniform initial states.
    #[serde(rename = "self-imitation")]
    SelfImitation,
    /// Autonomous filtered BC: no operator; BC on the demonstrations and its own successful
    /// rollouts, uniform initial states.
    #[serde(rename = "filtered-bc")]
    FilteredBc,
    /// Autonomous batch-online IDQL: no operator; the actor by BC on the demonstrations, the
    /// critic on every rollout, best-of-N reranking; uniform initial states.
    #[serde(rename = "batch-online-idql")]
    BatchOnlineIdql,
}

/// Which frames an arm's actor imitates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Imitate {
    /// D_h: the human frames of successful episodes.
    HumanFrames,
    /// Every frame of every episode (self-imitation).
    Everything,
    /// Every frame of the successful episodes (filtered BC).
    Successes,
}

impl Method {
    /// Every method, in report order.
    pub const ALL: [Method; 7] = [
        Method::HgDagger,
        Method::HgDaggerMulligan,
        Method::HilIdql,
        Method::HilIdqlMulligan,
        Method::SelfImitation,
        Method::FilteredBc,
        Method::BatchOnlineIdql,
    ];

    /// The stable name, as in the configuration.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::HgDagger => "hg-dagger",
            Method::HgDaggerMulligan => "hg-dagger+mulligan",
            Method::HilIdql => "hil-idql",
            Method::HilIdqlMulligan => "hil-idql+mulligan",
            Method::SelfImitation => "self-imitation",
            Method::FilteredBc => "filtered-bc",
            Method::BatchOnlineIdql => "batch-online-idql",
        }
    }

    /// The method named `name`.
    pub fn parse(name: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.as_str() == name)
    }

    /// Whether it chooses initial states with Alg. 2 and records counterfactual demos.
    pub fn mulligan(self) -> bool {
        matches!(self, Method::HgDaggerMulligan | Method::HilIdqlMulligan)
    }

    /// Whether it trains a critic and reranks the actor's samples with it.
    pub fn critic(self) -> bool {
        matches!(self, Method::HilIdql | Method::HilIdqlMulligan | Method::BatchOnlineIdql)
    }

    /// Whether its rollouts run without an operator (the autonomous baselines).
    pub fn autonomous(self) -> bool {
        matches!(self, Method::SelfImitation | Method::FilteredBc | Method::BatchOnlineIdql)
    }

    /// Which frames its actor imitates.
    pub fn imitates(self) -> Imitate {
        match self {
            Method::SelfImitation => Imitate::Everything,
            Method::FilteredBc => Imitate::Successes,
            _ => Imitate::HumanFrames,
        }
    }
}

/// The policy at deployment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyConfig {
    /// N: actor samples reranked by the critic (critic arms, from `rerank_from_round`).
    pub best_of_n: usize,
    /// The first round whose critic arms rerank; earlier rounds deploy the actor alone.
    pub rerank_from_round: u32,
    /// H: the action chunk's length.
    pub horizon: usize,
    /// h: how many of a chunk's actions are executed before the next query.
    pub exec_horizon: usize,
    /// DDIM inference steps.
    pub ddim_steps: usize,
}

/// Training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Actor (BC) steps per round.
    pub actor_steps: usize,
    /// Critic (IQL) steps per round.
    pub critic_steps: usize,
    /// Minibatch size.
    pub batch: usize,
    /// Hidden layer widths of both networks.
    pub hidden: Vec<usize>,
}

/// A campaign.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Its name.
    pub name: String,
    /// The task plugin's id.
    pub task: String,
    /// The robot: `mujoco-sim`.
    pub robot: String,
    /// The campaign seed: every random choice derives from it.
    pub seed: u64,
    /// The arms, by method name.
    pub arms: Vec<String>,
    /// R: rounds after round 0.
    pub rounds: u32,
    /// M: episodes per round per arm (and round 0's demonstrations).
    pub budget: u32,
    /// K: evaluation states per round, shared by every arm.
    pub evaluation: u32,
    /// m_f: at most this many failures promoted per round.
    pub promotion_cap: u32,
    /// C: Sobol candidates for the coverage fill.
    pub candidates: u32,
    /// Hardness bias of the coverage fill (0 = plain farthest-point).
    pub hardness_bias: f64,
    /// Control steps before an episode is cut off.
    pub horizon_steps: u64,
    /// The policy.
    pub policy: PolicyConfig,
    /// Training.
    pub train: TrainConfig,
}

/// A configuration error, naming the field.
#[derive(Debug, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct ConfigError {
    /// The field (`policy.best_of_n`, ...), or `config` for a syntax error.
    pub field: String,
    /// What is wrong.
    pub problem: String,
}

fn bad(field: &str, problem: impl Into<String>) -> ConfigError {
    ConfigError { field: field.into(), problem: problem.into() }
}

/// The dotted key (`policy.best_of_n`) of the `key = value` line holding byte `at` of `text`.
fn key_at(text: &str, at: usize) -> Option<String> {
    let before = text.get(..at)?;
    let start = before.rfind('\n').map_or(0, |i| i + 1);
    let line = text[start..].lines().next()?;
    let key = line.split('=').next()?.trim();
    if key.is_empty() || key.starts_with('[') || !line.contains('=') {
        return None;
    }
    let section = before[..start]
        .lines()
        .rev()
        .find_map(|l| l.trim().strip_prefix('[').and_then(|l| l.split(']').next()).map(str::trim).map(str::to_owned));
    Some(match section {
        Some(s) => format!("{s}.{key}"),
        None => key.to_owned(),
    })
}

impl Config {
    /// Parses and checks a TOML configuration.
    pub fn parse(text: &str) -> Result<Config, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| {
            let field = e.span().and_then(|span| key_at(text, span.start)).unwrap_or_else(|| {
                // Missing or unknown fields are named in the message (`name`).
                e.message().split('`').nth(1).unwrap_or("config").to_owned()
            });
            bad(&field, e.message().trim().replace('\n', " "))
        })?;
        config.check()?;
        Ok(config)
    }

    /// Checks every field.
    pub fn check(&self) -> Result<(), ConfigError> {
        if self.name.trim().is_empty() {
            return Err(bad("name", "must not be empty"));
        }
        if self.robot != "mujoco-sim" {
            return Err(bad("robot", format!("{:?} is not available; the robots are: mujoco-sim", self.robot)));
        }
        if self.arms.is_empty() {
            return Err(bad("arms", "needs at least one arm"));
        }
        for (i, arm) in self.arms.iter().enumerate() {
            if Method::parse(arm).is_none() {
                let known: Vec<&str> = Method::ALL.iter().map(|m| m.as_str()).collect();
                return Err(bad(
                    &format!("arms[{i}]"),
                    format!("unknown method {arm:?} (known: {})", known.join(", ")),
                ));
            }
            if self.arms[..i].contains(arm) {
                return Err(bad(&format!("arms[{i}]"), format!("{arm:?} is listed twice")));
            }
        }
        let positive = |field: &str, v: u64, max: u64| {
            if v == 0 || v > max { Err(bad(field, format!("must be in 1..={max}, got {v}"))) } else { Ok(()) }
        };
        positive("rounds", u64::from(self.rounds), 100)?;
        positive("budget", u64::from(self.budget), 10_000)?;
        positive("evaluation", u64::from(self.evaluation), 10_000)?;
        positive("candidates", u64::from(self.candidates), 1 << 22)?;
        positive("horizon_steps", self.horizon_steps, 100_000)?;
        if self.promotion_cap > self.budget {
            return Err(bad(
                "promotion_cap",
                format!("must not exceed budget ({}), got {}", self.budget, self.promotion_cap),
            ));
        }
        if !(self.hardness_bias.is_finite() && self.hardness_bias >= 0.0) {
            return Err(bad("hardness_bias", format!("must be finite and >= 0, got {}", self.hardness_bias)));
        }
        let p = &self.policy;
        positive("policy.best_of_n", p.best_of_n as u64, 4096)?;
        positive("policy.horizon", p.horizon as u64, 256)?;
        positive("policy.exec_horizon", p.exec_horizon as u64, p.horizon as u64)?;
        positive("policy.ddim_steps", p.ddim_steps as u64, 1000)?;
        let t = &self.train;
        positive("train.actor_steps", t.actor_steps as u64, 1_000_000)?;
        positive("train.critic_steps", t.critic_steps as u64, 1_000_000)?;
        positive("train.batch", t.batch as u64, 65_536)?;
        if t.hidden.is_empty() || t.hidden.iter().any(|&h| h == 0 || h > 4096) {
            return Err(bad("train.hidden", "needs 1 or more layers of 1..=4096 units"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_valid() {
        let c = Config::parse(DEFAULT).unwrap();
        assert_eq!(c.task, "square-broad");
        assert!(c.arms.iter().all(|a| Method::parse(a).is_some()) && c.arms.len() >= 2);
    }

    #[test]
    fn errors_name_the_field() {
        let with = |from: &str, to: &str| {
            assert!(DEFAULT.contains(from), "{from}");
            Config::parse(&DEFAULT.replacen(from, to, 1)).unwrap_err().field
        };
        assert_eq!(with("rounds = ", "rounds = 0 #"), "rounds");
        assert_eq!(with("arms = [", "arms = [\"dagger\", "), "arms[0]");
        assert_eq!(with("best_of_n = ", "best_of_n = 0 #"), "policy.best_of_n");
        assert_eq!(with("robot = \"mujoco-sim\"", "robot = \"franka\""), "robot");
        assert_eq!(with("seed = ", "sed = 1\nseed = "), "sed");
        assert_eq!(with("best_of_n = 8", "best_of_n = -1"), "policy.best_of_n");
        assert_eq!(with("hidden = [128, 128]", "hidden = \"wide\""), "train.hidden");
    }
}
