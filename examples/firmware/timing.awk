# Instructions per mk_control_f32 call on each path of timing.c, from a QEMU -d exec log
# (one "Trace ... SYMBOL" line per instruction with -singlestep): from entering
# mk_mark_<path> to entering mk_mark_end. Prints one line per path: worst, mean, calls.
$1 == "Trace" {
  f = $NF
  if (f != last) {
    if (f == "mk_mark_end" && path != "") {
      calls[path]++
      total[path] += n
      if (n > worst[path]) worst[path] = n
      path = ""
    } else if (f ~ /^mk_mark_/ && f != "mk_mark_end") {
      path = substr(f, 9)
      n = -1
      order[++paths] = path
    }
  }
  last = f
  if (path != "") n++
}
END {
  if (!paths) exit 1
  for (i = 1; i <= paths; i++) {
    p = order[i]
    if (p in seen) continue
    seen[p] = 1
    printf "timing_%s: worst %d, mean %.1f over %d calls\n", p, worst[p], total[p] / calls[p], calls[p]
  }
}
