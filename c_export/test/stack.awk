# stack.awk: worst-case stack of a controller's step, from gcc -fcallgraph-info=su (.ci files).
# Usage: awk -v p=PROGRAM -f stack.awk build/<core>/obj/*.ci
# The deepest path's sum of frames through firmware functions; calls into libgcc helpers
# (__aeabi_*) are marked with "+" because their frames are not in the graph.
/^node:/ {
    t = $0; sub(/.*title: "/, "", t); sub(/".*/, "", t)
    if (match($0, /[0-9]+ bytes/)) {
        frame[t] = substr($0, RSTART, RLENGTH) + 0
        known[t] = 1
    }
}
/^edge:/ {
    s = $0; sub(/.*sourcename: "/, "", s); sub(/".*/, "", s)
    d = $0; sub(/.*targetname: "/, "", d); sub(/".*/, "", d)
    key = s SUBSEP d
    if (!(key in seen)) { seen[key] = 1; n[s]++; callee[s, n[s]] = d }
}
function worst(f, depth,   i, best, w) {
    if (depth > 32) { return 0 }  # the firmware has no recursion; a guard all the same
    if (!(f in known)) { ext = 1; return 0 }
    best = 0
    for (i = 1; i <= n[f]; i++) { w = worst(callee[f, i], depth + 1); if (w > best) best = w }
    return frame[f] + best
}
END {
    roots["refgen"] = "ddt_refgen_step"; roots["lqr"] = "ddt_lqr_step"; roots["pid"] = "ddt_pid_step"
    roots["flc_exact"] = "ddt_flc_step_exact"; roots["flc_lut"] = "ddt_flc_step_lut"
    roots["lqi"] = "ddt_lqi_step"; roots["lqg"] = "ddt_lqg_step"; roots["lqgi"] = "ddt_lqgi_step"
    roots["pose_est"] = "ddt_pose_est_step"; roots["pose_law"] = "ddt_pose_law_step"
    roots["tracker"] = "ddt_tracker_step"
    ext = 0
    if (p == "all") {
        best = 0
        # the `all` size program's units (the LQG is not in it: it is in the tracker's)
        for (r in roots) if (r != "tracker" && r != "lqg" && r != "lqgi") { w = worst(roots[r], 0); if (w > best) best = w }
    } else if (p == "outer") {
        best = worst(roots["pose_est"], 0); w = worst(roots["pose_law"], 0); if (w > best) best = w
    } else {
        best = worst(roots[p], 0)
    }
    printf "%d%s", best, ext ? "+" : ""
}
