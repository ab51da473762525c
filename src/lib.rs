//! drive: a scriptable Rust runtime for DRIVE, distributional model-based
//! reinforcement learning via variational inference.
//!
//! The layers below mirror `DESIGN.md`; each knows only the ones beneath it:
//!
//! ```text
//! env ──frames──▶ replay ──batches──▶ world_model ──latents──▶ behavior
//!  ▲                                                              │
//!  └──────────────────────── actions ◀── agent ◀──────────────────┘
//! script (Rhai registrations) sits on top; cli and repl are thin front ends
//! over one runtime that builds the engine.
//! ```

pub mod agent;
pub mod behavior;
pub mod bench;
pub mod beneath;
pub mod cli;
pub mod clock;
pub mod device;
pub mod durable;
pub mod env;
pub mod interrupts;
pub mod nn;
pub mod plot;
pub mod repl;
pub mod replay;
pub mod report;
pub mod run;
pub mod runtime;
pub mod script;
pub mod settings;
pub mod stdlib;
pub mod sweep;
pub mod world_model;
