//! `ar-world`: the thin binary over [`ar_world::run`].

fn main() -> anyhow::Result<()> {
    stack::service_main(stack::service::ServiceName::World, ar_world::run)
}
