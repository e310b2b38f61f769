//! `ar-perception`: see `stack::service::perception`.

fn main() -> anyhow::Result<()> {
    stack::service_main(stack::service::ServiceName::Perception)
}
