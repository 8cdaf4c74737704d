//! The scenes' named cameras rendered by MuJoCo's own offscreen renderer (mujoco-rs's
//! `renderer`), headless: an EGL context on the first EGL device that gives one, which on a
//! machine without a GPU is Mesa's software OpenGL (Debian's `libegl1`, `libegl-mesa0`,
//! `libgl1-mesa-dri`). Two cameras, like robomimic's: [`AGENTVIEW`], in front of the table
//! looking down at it, and [`EYE_IN_HAND`], on the hand looking down between the fingers.
//! Frames are `rgb8` rows top to bottom, the same bytes for the same state (the scenes render
//! without shadows or multisampling, which also keeps software rendering fast).
//!
//! A renderer holds its OpenGL context, which lives on the thread that made it: [`Cameras`] is
//! made, used and dropped on one thread.

use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use mulligan_robot::RobotError;

use crate::sim::Sim;

/// The front camera's name.
pub const AGENTVIEW: &str = "agentview";
/// The wrist camera's name.
pub const EYE_IN_HAND: &str = "eye_in_hand";
/// The cameras every scene has.
pub const NAMES: [&str; 2] = [AGENTVIEW, EYE_IN_HAND];
/// The largest frame side the scenes' offscreen buffer takes.
pub const MAX_SIDE: u32 = 512;

/// A camera to render: its name (one of [`NAMES`]) and frame size.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CameraSpec {
    /// [`AGENTVIEW`] or [`EYE_IN_HAND`].
    pub name: String,
    /// Columns (8 to [`MAX_SIDE`]).
    pub width: u32,
    /// Rows (8 to [`MAX_SIDE`]).
    pub height: u32,
}

impl CameraSpec {
    /// Refuses a camera the scenes lack or a size out of range, naming it.
    pub fn check(&self) -> Result<(), String> {
        if !NAMES.contains(&self.name.as_str()) {
            return Err(format!("{:?} is not a camera of the simulator ({})", self.name, NAMES.join(", ")));
        }
        for (what, v) in [("width", self.width), ("height", self.height)] {
            if !(8..=MAX_SIDE).contains(&v) {
                return Err(format!("camera {}: {what} {v} is not 8 to {MAX_SIDE} pixels", self.name));
            }
        }
        Ok(())
    }
}

/// One renderer per camera.
pub struct Cameras {
    renderers: Vec<(usize, MjRenderer)>,
}

fn backend(what: &str) -> impl Fn(mujoco_rs::renderer::RendererError) -> RobotError + '_ {
    move |e| {
        RobotError::Backend(format!(
            "camera rendering ({what}): {e:?} (headless rendering needs EGL: Debian's libegl1, libegl-mesa0 and libgl1-mesa-dri)"
        ))
    }
}

impl Cameras {
    /// Renderers for `specs` on `sim`'s scene (an OpenGL context each).
    pub fn new(sim: &Sim, specs: &[CameraSpec]) -> Result<Self, RobotError> {
        let model = sim.data().model();
        let mut renderers = Vec::with_capacity(specs.len());
        for spec in specs {
            spec.check().map_err(RobotError::Backend)?;
            // The Panda's hand camera is robosuite's, prefixed with the robot's name.
            let id = model
                .name_to_id(MjtObjBase::mjOBJ_CAMERA, &spec.name)
                .or_else(|| model.name_to_id(MjtObjBase::mjOBJ_CAMERA, &format!("robot0_{}", spec.name)))
                .ok_or_else(|| RobotError::Backend(format!("the scene has no camera {:?}", spec.name)))?;
            let r = MjRenderer::builder()
                .width(spec.width)
                .height(spec.height)
                .rgb(true)
                .depth(false)
                .build(model)
                .map_err(backend(&spec.name))?;
            renderers.push((id, r));
        }
        Ok(Self { renderers })
    }

    /// Every camera's frame of `sim`'s current state, `rgb8` rows top to bottom.
    pub fn render(&mut self, sim: &mut Sim) -> Result<Vec<Vec<u8>>, RobotError> {
        let mut frames = Vec::with_capacity(self.renderers.len());
        for (id, r) in &mut self.renderers {
            r.set_camera(MjvCamera::new_fixed(*id));
            r.sync_data(sim.data_mut()).map_err(backend("scene"))?;
            r.render().map_err(backend("render"))?;
            frames.push(
                r.rgb_flat().ok_or_else(|| RobotError::Backend("the renderer gave no RGB frame".into()))?.to_vec(),
            );
        }
        Ok(frames)
    }
}
