//! The autoencoder of predicted shapes (appendix C.3): the model
//! (`model`: GCN encoder, FoldingNet decoder, latent neighbours) and its
//! trainer and evaluation (`train`), with the latent of any predicted mesh
//! (`train::latents`) for the policies.

pub mod model;
pub mod train;
