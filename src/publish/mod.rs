//! iceoryx2 payload types and the publishing side.
