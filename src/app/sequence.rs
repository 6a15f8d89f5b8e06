//! The workbench's touch sequence: touches on one still object, recognized jointly after each
//! one, with the proposed next touch (no egui types; `panels_ui` draws it).

use std::path::Path;
use std::sync::Arc;

use nalgebra::{Matrix3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::session::SequenceTruth;
use super::state::{Job, Workbench};
use crate::experiment::multitouch::{Pose, touch_at};
use crate::recognition::joint::JointRecognition;
use crate::recognition::propose::{Proposal, ProposeParams, propose};
use crate::recognition::{JointParams, Model, Progress, Recognition, RecognizeParams, extend};
use crate::touch::Touch;

/// Most touches a sequence holds.
pub const MAX_SEQUENCE_TOUCHES: usize = 20;

/// Touches on one still object and what they say together.
#[derive(Default)]
pub struct TouchSequence {
    /// The touches, in order, in one sensor frame.
    pub touches: Vec<Touch>,
    /// When simulated here: the object and its pose.
    pub truth: Option<SequenceTruth>,
    /// Each touch's own recognition, once run.
    pub singles: Vec<Recognition>,
    /// The joint answer after 1, 2, … touches.
    pub prefixes: Vec<Arc<JointRecognition>>,
    /// Where to touch next, after the last.
    pub proposal: Option<Proposal>,
    /// The running update.
    pub job: Option<Job<Result<SequenceUpdate, String>>>,
}

/// What a background update of the sequence computed.
pub struct SequenceUpdate {
    /// Every touch's own recognition.
    pub singles: Vec<Recognition>,
    /// Every prefix's joint answer.
    pub prefixes: Vec<Arc<JointRecognition>>,
    /// The proposal after the last touch.
    pub proposal: Proposal,
}

impl TouchSequence {
    /// The joint answer after every touch so far.
    pub fn latest(&self) -> Option<&JointRecognition> {
        self.prefixes.last().map(Arc::as_ref)
    }
}

impl SequenceTruth {
    fn pose(&self) -> Pose {
        let r = &self.rotation;
        Pose {
            rotation: Matrix3::new(r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2]),
            translation: Vector3::from(self.translation),
        }
    }
}

/// Brings the sequence's answers up to date: the prefixes already answered (`prefixes`, with
/// their touches' recognitions in `singles`) are kept, the touches after them are added one by
/// one ([`extend`]), then the next touch is proposed.
fn update(
    models: &[Model],
    touches: &[Touch],
    mut singles: Vec<Recognition>,
    mut prefixes: Vec<Arc<JointRecognition>>,
    params: &RecognizeParams,
    progress: &Progress,
) -> Result<SequenceUpdate, String> {
    let joint = JointParams::default();
    prefixes.truncate(singles.len().min(touches.len()));
    singles.truncate(prefixes.len());
    for k in prefixes.len() + 1..=touches.len() {
        prefixes
            .push(Arc::new(extend(models, &touches[..k], &mut singles, params, &joint, progress).map_err(|e| format!("touch {k}: {e}"))?));
    }
    let last = prefixes.last().ok_or("the sequence is empty")?;
    let proposal = propose(models, last, &params.confidence, &joint, &ProposeParams::default());
    Ok(SequenceUpdate { singles, prefixes, proposal })
}

impl Workbench {
    /// Adds a simulated touch of the shown model near `p_model` to the sequence (the object
    /// stays at the sequence's pose, drawn from the seed at its first touch) and starts the
    /// joint recognition.
    pub fn add_sequence_touch_at(&mut self, p_model: Option<Point3<f64>>) -> Result<(), String> {
        let models = self.models.clone();
        let model = models.get(self.model).ok_or("no model loaded")?;
        if self.sequence.touches.len() >= MAX_SEQUENCE_TOUCHES {
            return Err(format!("a sequence holds at most {MAX_SEQUENCE_TOUCHES} touches: clear it first"));
        }
        let truth = match &self.sequence.truth {
            Some(t) if t.model != model.name => {
                return Err(format!(
                    "this sequence is on {}: one object does not move between touches; clear the sequence to touch {}",
                    t.model, model.name
                ));
            }
            Some(t) => t.clone(),
            None if !self.sequence.touches.is_empty() => {
                return Err("this sequence was loaded from files: its object is not simulated here; add files or clear it".into());
            }
            None => {
                let pose = Pose::random(&mut ChaCha8Rng::seed_from_u64(self.seed));
                let r = pose.rotation;
                SequenceTruth {
                    model: model.name.clone(),
                    rotation: [[r[(0, 0)], r[(0, 1)], r[(0, 2)]], [r[(1, 0)], r[(1, 1)], r[(1, 2)]], [r[(2, 0)], r[(2, 1)], r[(2, 2)]]],
                    translation: [pose.translation.x, pose.translation.y, pose.translation.z],
                    contacts_model: Vec::new(),
                }
            }
        };
        let seed = self.seed.wrapping_mul(7919).wrapping_add(self.sequence.touches.len() as u64);
        let (touch, contact) = touch_at(model, p_model, &truth.pose(), &self.simulate, seed).map_err(|e| e.to_string())?;
        self.refuse_repeat(&touch, "a touch there")?;
        let mut truth = truth;
        truth.contacts_model.push([contact.x, contact.y, contact.z]);
        self.sequence.truth = Some(truth);
        self.sequence.touches.push(touch);
        self.status = format!(
            "touch {} of the sequence on {} at [{:.1}, {:.1}, {:.1}]",
            self.sequence.touches.len(),
            model.name,
            contact.x,
            contact.y,
            contact.z
        );
        self.start_sequence_update()
    }

    /// Adds a touch file to the sequence (its sensor frame must be the sequence's).
    pub fn add_sequence_touch_file(&mut self, path: &Path) -> Result<(), String> {
        if self.sequence.touches.len() >= MAX_SEQUENCE_TOUCHES {
            return Err(format!("a sequence holds at most {MAX_SEQUENCE_TOUCHES} touches: clear it first"));
        }
        let touch = Touch::read(path).map_err(|e| e.to_string())?;
        if self.sequence.truth.is_some() {
            return Err("this sequence is simulated here: clear it before adding touch files".into());
        }
        self.refuse_repeat(&touch, &path.display().to_string())?;
        self.sequence.touches.push(touch);
        self.status = format!("touch {} of the sequence: {}", self.sequence.touches.len(), path.display());
        self.start_sequence_update()
    }

    /// Refuses a touch (`what`) that repeats the samples of one in the sequence
    /// ([`Touch::repeats`]): the joint answer would count the same contact twice.
    fn refuse_repeat(&self, touch: &Touch, what: &str) -> Result<(), String> {
        match self.sequence.touches.iter().position(|t| t.repeats(touch)) {
            Some(k) => Err(format!(
                "{what} repeats the samples of touch {} of the sequence (each within {} mm): the touches of one object must be separate contacts",
                k + 1,
                crate::touch::format::REPEATED_SAMPLE_MM
            )),
            None => Ok(()),
        }
    }

    /// Takes the proposed next touch: simulated where the proposal points, on the object as it
    /// really lies (only for a sequence simulated here).
    pub fn take_proposal(&mut self) -> Result<(), String> {
        let next = self.sequence.proposal.as_ref().and_then(|p| p.next.clone()).ok_or("no touch proposed")?;
        let truth = self.sequence.truth.clone().ok_or("the proposal is where to touch the real object: this sequence came from files")?;
        let model_index = self.models.iter().position(|m| m.name == truth.model).ok_or("the sequence's object is not loaded")?;
        self.select_model(model_index);
        self.add_sequence_touch_at(Some(truth.pose().to_model(&next.point)))
    }

    /// Forgets the sequence.
    pub fn clear_sequence(&mut self) {
        if let Some(job) = &self.sequence.job {
            job.progress.cancel.store(true, std::sync::atomic::Ordering::Relaxed);
        }
        self.sequence = Default::default();
        self.status = "sequence cleared".into();
    }

    /// Starts the background update of the sequence's answers.
    pub fn start_sequence_update(&mut self) -> Result<(), String> {
        if self.sequence.touches.is_empty() {
            return Ok(());
        }
        if self.models.is_empty() {
            self.pending_sequence = true;
            return Ok(());
        }
        if let Some(mut job) = self.sequence.job.take() {
            job.progress.cancel.store(true, std::sync::atomic::Ordering::Relaxed);
            let _ = job.wait();
        }
        let models = self.models.clone();
        let touches = self.sequence.touches.clone();
        let singles: Vec<Recognition> = self.sequence.singles.clone();
        let prefixes = self.sequence.prefixes.clone();
        let params = self.params;
        self.sequence.job =
            Some(Job::spawn("recognizing the sequence", move |progress| update(&models, &touches, singles, prefixes, &params, &progress)));
        Ok(())
    }

    /// Takes a finished update in.
    pub(super) fn finish_sequence(&mut self, r: std::thread::Result<Result<SequenceUpdate, String>>) {
        self.sequence.job = None;
        match r {
            Ok(Ok(u)) => {
                let n = u.prefixes.len();
                if let Some(logger) = &mut self.recorder {
                    for (k, j) in u.prefixes.iter().enumerate().skip(self.sequence.prefixes.len()) {
                        logger.log_joint(k, &self.sequence.touches[..=k], j);
                    }
                    logger.log_proposal(n.saturating_sub(1), &u.proposal);
                }
                self.sequence.singles = u.singles;
                self.sequence.prefixes = u.prefixes;
                self.sequence.proposal = Some(u.proposal);
                if let Some(j) = self.sequence.latest() {
                    self.status = format!(
                        "after {n} touch{}: {} (confidence {:.3}){}",
                        if n == 1 { "" } else { "es" },
                        j.recognized.as_deref().unwrap_or("unknown"),
                        j.confidence,
                        if j.decided { ", decided" } else { "" }
                    );
                    let lead = j.recognized.clone().or_else(|| j.models.first().filter(|m| m.best().is_some()).map(|m| m.name.clone()));
                    if let Some(name) = lead {
                        self.select_model_by_name(&name);
                    }
                }
            }
            Ok(Err(e)) => self.status = format!("error: {e}"),
            Err(_) => self.status = "error: the sequence's recognition failed unexpectedly".into(),
        }
    }
}
