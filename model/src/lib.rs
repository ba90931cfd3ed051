//! The ImFace network (filled by the model issue).
