//! arch3d-viewer: scans, clouds and fused meshes on screen, coloured by decoding quality, by
//! view, or by the signed deviation from a reference (with its colour bar and histogram). It
//! reads files only through the engine ([`arch3d_engine::io::Model`]) and measures deviations
//! only with the engine's trueness index: no pipeline logic of its own.

pub mod app;
pub mod camera;
pub mod colour;
pub mod deviation;
pub mod guidance;
pub mod live;
pub mod offscreen;
pub mod refuse;
pub mod render;
pub mod scene;
pub mod views;
