//! The episode file's channel table: the fixed topics by slot (camera topics follow) and the
//! JSON schema of each of Mulligan's own records.

use super::*;

pub(super) const TOPICS: usize = 11;
pub(super) const T_HEADER: usize = 0;
pub(super) const T_OBS: usize = 1;
pub(super) const T_ACTION: usize = 2;
pub(super) const T_CHUNK: usize = 3;
pub(super) const T_STAGE: usize = 4;
pub(super) const T_INTERVENTION: usize = 5;
pub(super) const T_CF: usize = 6;
pub(super) const T_JOINTS: usize = 7;
pub(super) const T_POSE: usize = 8;
pub(super) const T_POSE_CMD: usize = 9;
pub(super) const T_GRIPPER_CMD: usize = 10;

/// The fixed topics, by channel slot (camera topics follow).
pub const TOPIC_NAMES: [&str; TOPICS] = [
    "/mulligan/header",
    "/mulligan/observation",
    "/mulligan/action",
    "/mulligan/action_chunk",
    "/mulligan/stage",
    "/mulligan/intervention",
    "/mulligan/counterfactual",
    "/robot/joint_states",
    "/robot/ee_pose",
    "/robot/command/ee_pose",
    "/robot/command/gripper",
];

pub(super) fn number_array() -> Value {
    json!({"type": "array", "items": {"type": ["number", "null"]}})
}

pub(super) fn json_schema(slot: usize) -> (&'static str, Value) {
    let step = json!({"type": "integer", "minimum": 0});
    let object = |title: &str, props: Value| {
        let required: Vec<&String> = props.as_object().map(|m| m.keys().collect()).unwrap_or_default();
        json!({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, "type": "object",
               "properties": props, "required": required})
    };
    match slot {
        T_HEADER => {
            let mut header = object(
                "mulligan.EpisodeHeader",
                json!({"task": {"type": "string"}, "plugin_version": {"type": "string"}, "initial_state": {},
                       "arm_label": {"type": "string"}, "episode_id": {"type": "integer"},
                       "purpose": {"type": "string", "enum": ["demo", "counterfactual", "collection", "evaluation"]}}),
            );
            // Optional: the names of the observation's values, when the runner gives them.
            header["properties"]["observation_layout"] = json!({"type": "array", "items": {"type": "string"}});
            ("mulligan.EpisodeHeader", header)
        }
        T_OBS => {
            ("mulligan.Observation", object("mulligan.Observation", json!({"step": step, "values": number_array()})))
        }
        T_ACTION => (
            "mulligan.Action",
            object(
                "mulligan.Action",
                json!({"step": step, "source": {"type": "string", "enum": ["human", "policy"]}, "values": number_array()}),
            ),
        ),
        T_CHUNK => (
            "mulligan.ActionChunk",
            object(
                "mulligan.ActionChunk",
                json!({"step": step, "chunk": {"type": "array", "items": number_array()},
                       "bon_scores": number_array(), "chosen": {"type": "integer", "minimum": 0}}),
            ),
        ),
        T_STAGE => (
            "mulligan.StageEvent",
            object(
                "mulligan.StageEvent",
                json!({"step": step, "stage": {"type": "string"},
                       "event": {"type": "string", "enum": ["enter", "complete", "fail"]}}),
            ),
        ),
        T_INTERVENTION => (
            "mulligan.Intervention",
            object(
                "mulligan.Intervention",
                json!({"step": step, "event": {"type": "string", "enum": ["start", "stop"]}}),
            ),
        ),
        _ => (
            "mulligan.Counterfactual",
            object("mulligan.Counterfactual", json!({"step": step, "note": {"type": "string"}})),
        ),
    }
}
