//! Reading PyTorch checkpoints (zip and legacy pickle formats) without Python, and writing
//! safetensors.
