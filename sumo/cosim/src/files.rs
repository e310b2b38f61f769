//! SUMO's files that co-simulation reads: the configuration (for its network), the network
//! (for which of the paper's scenarios a route plays) and the SSM device's conflict log.

use crate::CosimError;
use ipc_schema::ScenarioKind;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn read(path: &Path) -> Result<String, CosimError> {
    std::fs::read_to_string(path).map_err(CosimError::io(path))
}

fn bad(path: &Path, detail: impl Into<String>) -> CosimError {
    CosimError::BadFile {
        path: path.to_path_buf(),
        detail: detail.into(),
    }
}

/// The network file a `.sumocfg` names, relative to the configuration's directory.
pub fn net_file_of(config: &Path) -> Result<PathBuf, CosimError> {
    let text = read(config)?;
    let doc = roxmltree::Document::parse(&text).map_err(|e| bad(config, e.to_string()))?;
    let value = doc
        .descendants()
        .find(|n| n.has_tag_name("net-file"))
        .and_then(|n| n.attribute("value"))
        .ok_or_else(|| bad(config, "no <net-file value=...> in <input>"))?;
    let first = value
        .split([',', ' '])
        .find(|s| !s.is_empty())
        .unwrap_or(value);
    Ok(config.parent().unwrap_or(Path::new(".")).join(first))
}

/// What a SUMO network says about the routes through it.
#[derive(Clone, Debug, Default)]
pub struct NetworkFacts {
    /// Edges of every roundabout.
    roundabout_edges: Vec<String>,
    /// Per normal edge, its end junction.
    to_junction: BTreeMap<String, String>,
    /// Per junction, its incoming and outgoing normal edges.
    degree: BTreeMap<String, (usize, usize)>,
}

impl NetworkFacts {
    pub fn read(net: &Path) -> Result<NetworkFacts, CosimError> {
        let text = read(net)?;
        let doc = roxmltree::Document::parse(&text).map_err(|e| bad(net, e.to_string()))?;
        let mut facts = NetworkFacts::default();
        for node in doc.root_element().children().filter(|n| n.is_element()) {
            match node.tag_name().name() {
                "roundabout" => facts.roundabout_edges.extend(
                    node.attribute("edges")
                        .unwrap_or_default()
                        .split_whitespace()
                        .map(str::to_string),
                ),
                "edge" if node.attribute("function").is_none() => {
                    let (Some(id), Some(from), Some(to)) = (
                        node.attribute("id"),
                        node.attribute("from"),
                        node.attribute("to"),
                    ) else {
                        continue;
                    };
                    facts.to_junction.insert(id.to_string(), to.to_string());
                    facts.degree.entry(to.to_string()).or_default().0 += 1;
                    facts.degree.entry(from.to_string()).or_default().1 += 1;
                }
                _ => {}
            }
        }
        if facts.to_junction.is_empty() {
            return Err(bad(net, "no edges: not a SUMO network"));
        }
        Ok(facts)
    }

    /// Which of the paper's scenarios a route through `edges` plays: a roundabout when it
    /// drives on one; a merge when it passes a junction where two roads become one; else an
    /// intersection.
    pub fn kind_of(&self, edges: &[String]) -> ScenarioKind {
        if edges.iter().any(|e| self.roundabout_edges.contains(e)) {
            return ScenarioKind::Roundabout;
        }
        let merges = edges[..edges.len().saturating_sub(1)].iter().any(|e| {
            self.to_junction
                .get(e)
                .and_then(|j| self.degree.get(j))
                .is_some_and(|&(incoming, outgoing)| incoming == 2 && outgoing == 1)
        });
        if merges {
            ScenarioKind::Merge
        } else {
            ScenarioKind::Intersection
        }
    }
}

/// One conflict the SSM device logged.
#[derive(Clone, Debug, PartialEq)]
pub struct SsmConflict {
    pub ego: String,
    pub foe: String,
    pub begin_s: f64,
    pub end_s: f64,
    /// Post-encroachment time; `None` when SUMO gave none ("NA").
    pub pet_s: Option<f64>,
    pub min_ttc_s: Option<f64>,
}

/// The conflicts of an SSM output file.
pub fn read_ssm(path: &Path) -> Result<Vec<SsmConflict>, CosimError> {
    let text = read(path)?;
    let doc = roxmltree::Document::parse(&text).map_err(|e| bad(path, e.to_string()))?;
    let number = |node: Option<roxmltree::Node<'_, '_>>, attr: &str| {
        node.and_then(|n| n.attribute(attr))
            .and_then(|v| v.parse::<f64>().ok())
            .filter(|v| v.is_finite())
    };
    let mut out = Vec::new();
    for conflict in doc.descendants().filter(|n| n.has_tag_name("conflict")) {
        let child = |tag: &str| conflict.children().find(|c| c.has_tag_name(tag));
        out.push(SsmConflict {
            ego: conflict.attribute("ego").unwrap_or_default().to_string(),
            foe: conflict.attribute("foe").unwrap_or_default().to_string(),
            begin_s: number(Some(conflict), "begin").unwrap_or(f64::NAN),
            end_s: number(Some(conflict), "end").unwrap_or(f64::NAN),
            pet_s: number(child("PET"), "value"),
            min_ttc_s: number(child("minTTC"), "value"),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("ar-cosim-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).ok();
        let path = dir.join(name);
        std::fs::write(&path, text).ok();
        path
    }

    #[test]
    fn ssm_conflicts_are_read_with_their_pet() {
        let path = scratch(
            "ssm.xml",
            r#"<SSMLog>
  <conflict begin="9.80" end="14.20" ego="AV" foe="h1">
    <minTTC time="10.6" position="1,2" type="O" value="2.31" speed="7"/>
    <PET time="12.8" position="1,2" type="E" value="1.30" speed="7"/>
  </conflict>
  <conflict begin="3" end="4" ego="h1" foe="AV"><PET value="NA"/></conflict>
</SSMLog>"#,
        );
        let conflicts = read_ssm(&path).expect("parsed");
        assert_eq!(conflicts.len(), 2);
        assert_eq!(conflicts[0].pet_s, Some(1.3));
        assert_eq!(conflicts[0].min_ttc_s, Some(2.31));
        assert_eq!(
            (conflicts[1].ego.as_str(), conflicts[1].pet_s),
            ("h1", None)
        );
        let broken = scratch("broken.xml", "<SSMLog><conflict");
        assert!(matches!(read_ssm(&broken), Err(CosimError::BadFile { .. })));
    }

    #[test]
    fn the_kind_follows_the_network() {
        let path = scratch(
            "net.xml",
            r#"<net>
  <edge id=":J_0" function="internal"/>
  <edge id="ramp" from="R" to="M"/><edge id="main_in" from="A" to="M"/>
  <edge id="main_out" from="M" to="B"/>
  <edge id="s_in" from="S" to="C"/><edge id="n_out" from="C" to="N"/>
  <edge id="ring" from="C" to="D"/>
  <roundabout nodes="C D" edges="ring"/>
</net>"#,
        );
        let facts = NetworkFacts::read(&path).expect("parsed");
        let edges = |list: &[&str]| list.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        assert_eq!(
            facts.kind_of(&edges(&["ramp", "main_out"])),
            ScenarioKind::Merge
        );
        assert_eq!(
            facts.kind_of(&edges(&["s_in", "n_out"])),
            ScenarioKind::Intersection
        );
        assert_eq!(
            facts.kind_of(&edges(&["s_in", "ring"])),
            ScenarioKind::Roundabout
        );
        let cfg = scratch(
            "a.sumocfg",
            r#"<configuration><input><net-file value="net.xml"/></input></configuration>"#,
        );
        assert_eq!(net_file_of(&cfg).ok(), Some(path));
    }
}
