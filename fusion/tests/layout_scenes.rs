//! The floor plan of the paper's scenes from the LiDAR alone (docs/design.md §7.2): the
//! same wall map and plan builder the engine runs, scored with the paper's
//! floor-plan metrics (RMSE of wall intersections, F-score of the floor area)
//! against `floorPlan.txt`. The plan is compared in the recording's LiDAR
//! frame, the frame of the ground truth (see `layoutctl eval`).
//!
//! Set `LAYOUTD_PLAN_DEBUG=1` to print every wall and corner (and with
//! `LAYOUTD_PLAN_WALL=<id>` the scan lines merged into that wall), and
//! `LAYOUTD_PLAN_DUMP=<dir>` to write the plan, the truth, the path and the
//! points in the ground truth's frame as `<dir>/<scene>.json`.

mod scene_plan;

use layoutd_dataset::parse_floorplan;
use layoutd_fusion::eval::{corner_rmse, f_score, register_plans, truth_corners, truth_region};
use scene_plan::{scene_plan, ScenePlan};
use std::path::PathBuf;

struct Scores {
    rmse: f64,
    f: f64,
    f_unclipped: f64,
    walls: usize,
}

fn scene(name: &str) -> Option<Scores> {
    let root = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/lidar-camera-dataset"
    ))
    .join(name);
    let fp = root.join("floorPlan.txt");
    let Ok(fp_text) = std::fs::read_to_string(&fp) else {
        println!("skipped: {} not found", fp.display());
        return None;
    };
    let truth: Vec<_> = parse_floorplan(name, &fp_text)
        .expect("floor plan parses")
        .into_iter()
        .map(layoutd_fusion::geometry::Segment2::from)
        .collect();
    let ScenePlan {
        plan,
        walls,
        scans,
        inserted,
    } = scene_plan(&root, name).expect("the scene's plan");
    let n = scans.len();
    let segs: Vec<_> = plan.walls.iter().map(|w| w.segment).collect();
    let t = register_plans(&segs, &truth).expect("registers to the ground truth");
    let tc = truth_corners(&truth);
    let rmse = corner_rmse(&plan.corners, &tc, &t).expect("corners");
    let tr = truth_region(&truth);
    let f = f_score(&plan.region, &tr, &t, 0.02, true).expect("f-score");
    let f_unclipped = f_score(&plan.region, &tr, &t, 0.02, false).expect("f-score");
    if let Some(dir) = std::env::var_os("LAYOUTD_PLAN_DUMP") {
        // Everything in the ground truth's frame, for a picture.
        let p = |q: nalgebra::Point2<f64>| {
            let r = t.apply(q);
            [r.x, r.y]
        };
        let json = serde_json::json!({
            "truth": truth.iter().map(|s| [s.a.x, s.a.y, s.b.x, s.b.y]).collect::<Vec<_>>(),
            "walls": plan.walls.iter().map(|w| (w.id, p(w.segment.a), p(w.segment.b))).collect::<Vec<_>>(),
            "corners": plan.corners.iter().map(|c| p(*c)).collect::<Vec<_>>(),
            "region": plan.region.iter().map(|c| p(*c)).collect::<Vec<_>>(),
            "path": scans.iter().map(|(q, _)| p(nalgebra::Point2::new(q.x, q.y))).collect::<Vec<_>>(),
            "points": scans.iter().flat_map(|(q, pts)| pts.iter().map(|x| p(q.apply(*x)))).collect::<Vec<_>>(),
        });
        let path = PathBuf::from(dir).join(format!("{name}.json"));
        std::fs::write(&path, json.to_string()).expect("dump written");
    }
    if std::env::var_os("LAYOUTD_PLAN_DEBUG").is_some() {
        for w in &plan.walls {
            let (a, b) = (t.apply(w.segment.a), t.apply(w.segment.b));
            println!(
                "  wall {:3} support {:3} length {:5.2}  ({:5.2},{:5.2})-({:5.2},{:5.2})",
                w.id,
                w.support,
                w.segment.length(),
                a.x,
                a.y,
                b.x,
                b.y
            );
        }
        if let Ok(want) = std::env::var("LAYOUTD_PLAN_WALL") {
            let want: u32 = want.parse().expect("wall id");
            for (k, id, l) in &inserted {
                if walls.resolve(*id) == Some(want) {
                    let (a, b) = (t.apply(l.segment.a), t.apply(l.segment.b));
                    println!(
                        "    scan {:3} id {id:3} ({:5.2},{:5.2})-({:5.2},{:5.2}) pts {} rms {:.3}",
                        k + 1,
                        a.x,
                        a.y,
                        b.x,
                        b.y,
                        l.points,
                        l.rms
                    );
                }
            }
        }
        for c in &tc {
            let d = plan
                .corners
                .iter()
                .map(|p| (t.apply(*p) - c).norm())
                .fold(f64::INFINITY, f64::min);
            println!("  truth corner ({:5.2},{:5.2}) nearest {d:.3}", c.x, c.y);
        }
    }
    println!(
        "{name}: {n} scans, {} walls, {} corners, RMSE {rmse:.3} m, F {:.1} % (GT extent), {:.1} % (all)",
        plan.walls.len(),
        plan.corners.len(),
        f * 100.0,
        f_unclipped * 100.0
    );
    Some(Scores {
        rmse,
        f,
        f_unclipped,
        walls: plan.walls.len(),
    })
}

#[test]
fn cluttered_scene_floor_plan() {
    let Some(s) = scene("cluttered-scene") else {
        return;
    };
    assert!(s.walls >= 8);
    // Regression guards a little below what this plan scores (RMSE 0.054 m,
    // F 97.0 %; the paper: 0.21 m and 96.2 %).
    assert!(s.rmse < 0.08, "RMSE {}", s.rmse);
    assert!(
        s.f > 0.95 && s.f_unclipped > 0.9,
        "F {} / {}",
        s.f,
        s.f_unclipped
    );
}

#[test]
fn noncluttered_scene_floor_plan() {
    let Some(s) = scene("noncluttered-scene") else {
        return;
    };
    assert!(s.walls >= 8);
    // Regression guards a little below what this plan scores (RMSE 0.123 m,
    // F 91.7 %: the explored floor beyond the ground truth's diagonal
    // closure counts against it).
    assert!(s.rmse < 0.15, "RMSE {}", s.rmse);
    assert!(
        s.f > 0.89 && s.f_unclipped > 0.55,
        "F {} / {}",
        s.f,
        s.f_unclipped
    );
}
