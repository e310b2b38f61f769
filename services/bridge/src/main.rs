//! `ar-bridge`: the thin binary over [`ar_bridge::run`].

fn main() -> anyhow::Result<()> {
    stack::service_main(stack::service::ServiceName::Bridge, ar_bridge::run)
}
