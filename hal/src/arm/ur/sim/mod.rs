//! A simulated UR e-Series controller that speaks the real one's
//! protocols on TCP: RTDE (30004), the dashboard (29999) and the script
//! ports (30001–30003), from one [`UrModel`] over the simulated arm.

mod model;
mod servers;
mod stock;

use std::io;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

use tokio::net::TcpListener;

pub use model::{
    CYCLE, SetpointRecord, UrFaults, UrModel, robot_mode, runtime, safety_bits, safety_mode,
};
pub use servers::CONTROLLER_VERSION;
pub use stock::HEADER as STOCK_PROGRAM_HEADER;

/// The real controller's ports.
pub mod ports {
    pub const DASHBOARD: u16 = 29999;
    pub const PRIMARY: u16 = 30001;
    pub const SECONDARY: u16 = 30002;
    pub const REALTIME: u16 = 30003;
    pub const RTDE: u16 = 30004;
}

/// Where the simulator serves (port 0: any free port).
#[derive(Debug, Clone, PartialEq)]
pub struct UrSimConfig {
    pub dashboard: SocketAddr,
    pub rtde: SocketAddr,
    /// The script ports: each takes programs (a real controller's 30003,
    /// 30001 and 30002).
    pub script: Vec<SocketAddr>,
}

impl UrSimConfig {
    /// The real ports on `host`.
    pub fn standard(host: std::net::IpAddr) -> Self {
        let at = |port| SocketAddr::new(host, port);
        Self {
            dashboard: at(ports::DASHBOARD),
            rtde: at(ports::RTDE),
            script: vec![
                at(ports::REALTIME),
                at(ports::PRIMARY),
                at(ports::SECONDARY),
            ],
        }
    }

    /// Ephemeral ports on loopback, one script port (tests, in-process).
    pub fn loopback_ephemeral() -> Self {
        let at = SocketAddr::from(([127, 0, 0, 1], 0));
        Self {
            dashboard: at,
            rtde: at,
            script: vec![at],
        }
    }
}

/// The bound simulator, not yet serving.
#[derive(Debug)]
pub struct UrSim {
    model: UrModel,
    dashboard: TcpListener,
    rtde: TcpListener,
    script: Vec<TcpListener>,
}

/// Where a running simulator serves; its task ends when aborted.
#[derive(Debug)]
pub struct UrSimHandle {
    pub dashboard: SocketAddr,
    pub rtde: SocketAddr,
    pub script: Vec<SocketAddr>,
    pub model: UrModel,
    task: Option<tokio::task::JoinHandle<()>>,
}

impl UrSimHandle {
    /// The task that runs the controller and its servers, to own
    /// elsewhere (dropping this handle otherwise stops it).
    pub fn into_task(mut self) -> Option<tokio::task::JoinHandle<()>> {
        self.task.take()
    }
}

impl Drop for UrSimHandle {
    fn drop(&mut self) {
        if let Some(task) = self.task.take() {
            task.abort();
        }
    }
}

impl UrSim {
    /// Binds every port.
    pub async fn bind(model: UrModel, config: &UrSimConfig) -> io::Result<Self> {
        let dashboard = TcpListener::bind(config.dashboard).await?;
        let rtde = TcpListener::bind(config.rtde).await?;
        let mut script = Vec::new();
        for addr in &config.script {
            script.push(TcpListener::bind(addr).await?);
        }
        Ok(Self {
            model,
            dashboard,
            rtde,
            script,
        })
    }

    /// Serves until the handle (or its task) is dropped.
    pub fn spawn(self) -> io::Result<UrSimHandle> {
        let dashboard = self.dashboard.local_addr()?;
        let rtde = self.rtde.local_addr()?;
        let script = self
            .script
            .iter()
            .map(TcpListener::local_addr)
            .collect::<io::Result<Vec<_>>>()?;
        let model = self.model.clone();
        let held = Arc::new(Mutex::new(Default::default()));
        let task = tokio::spawn(async move {
            // Dropping the set (this task aborted) stops every server.
            let mut servers = tokio::task::JoinSet::new();
            servers.spawn(self.model.clone().run());
            servers.spawn(servers::serve_rtde(self.rtde, self.model.clone(), held));
            servers.spawn(servers::serve_dashboard(self.dashboard, self.model.clone()));
            for l in self.script {
                servers.spawn(servers::serve_script(l, self.model.clone()));
            }
            while servers.join_next().await.is_some() {}
        });
        Ok(UrSimHandle {
            dashboard,
            rtde,
            script,
            model,
            task: Some(task),
        })
    }
}
