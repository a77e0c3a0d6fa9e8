// The replay page's viewer: draws each link's collision shapes (convex hulls of their surface points) in 3-D on a
// canvas, painter's order, with a time slider, play/pause and a camera that turns. No network, no libraries.
window.addEventListener("error", function (e) {
  document.body.setAttribute("data-error", String(e.message));
});
(function () {
  "use strict";
  var data = JSON.parse(document.getElementById("lfd-run").textContent);
  var canvas = document.getElementById("view");
  var ctx = canvas.getContext("2d");
  var slider = document.getElementById("time");
  var label = document.getElementById("label");
  var yaw = document.getElementById("yaw");
  var play = document.getElementById("play");
  slider.max = String(data.time.length - 1);
  var params = new URLSearchParams(window.location.search);
  if (params.has("t")) {
    var want = parseFloat(params.get("t"));
    var best = 0;
    for (var i = 0; i < data.time.length; i++) if (Math.abs(data.time[i] - want) < Math.abs(data.time[best] - want)) best = i;
    slider.value = String(best);
  }
  function rotate(q, p) {
    var w = q[0], x = q[1], y = q[2], z = q[3];
    var tx = 2 * (y * p[2] - z * p[1]), ty = 2 * (z * p[0] - x * p[2]), tz = 2 * (x * p[1] - y * p[0]);
    return [p[0] + w * tx + (y * tz - z * ty), p[1] + w * ty + (z * tx - x * tz), p[2] + w * tz + (x * ty - y * tx)];
  }
  function hull(pts) {
    pts = pts.slice().sort(function (a, b) { return a[0] - b[0] || a[1] - b[1]; });
    function cross(o, a, b) { return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]); }
    var lower = [], upper = [];
    pts.forEach(function (p) { while (lower.length >= 2 && cross(lower[lower.length - 2], lower[lower.length - 1], p) <= 0) lower.pop(); lower.push(p); });
    pts.slice().reverse().forEach(function (p) { while (upper.length >= 2 && cross(upper[upper.length - 2], upper[upper.length - 1], p) <= 0) upper.pop(); upper.push(p); });
    return lower.slice(0, -1).concat(upper.slice(0, -1));
  }
  function draw() {
    var k = parseInt(slider.value, 10);
    var a = parseFloat(yaw.value) * Math.PI / 180, el = 0.35;
    var poses = data.poses[k];
    var c = [0, 0, 0.2];
    poses.forEach(function (p) { c[0] += p[0] / poses.length; c[1] += p[1] / poses.length; });
    var polys = [];
    data.shapes.forEach(function (shapes, link) {
      var p = poses[link];
      shapes.forEach(function (points) {
        var proj = [], depth = 0;
        points.forEach(function (q) {
          var w = rotate([p[3], p[4], p[5], p[6]], q);
          var x = w[0] + p[0] - c[0], y = w[1] + p[1] - c[1], z = w[2] + p[2] - c[2];
          var u = Math.cos(a) * x + Math.sin(a) * y, v = -Math.sin(a) * x + Math.cos(a) * y;
          var sy = Math.cos(el) * z - Math.sin(el) * v, d = Math.sin(el) * z + Math.cos(el) * v;
          proj.push([u, sy]);
          depth += d / points.length;
        });
        polys.push({ pts: hull(proj), depth: depth, link: link });
      });
    });
    polys.sort(function (p, q) { return q.depth - p.depth; });
    var s = Math.min(canvas.width, canvas.height) / 0.9;
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    ctx.strokeStyle = "#999999";
    ctx.beginPath();
    var gy = canvas.height / 2 + (Math.cos(el) * (0 - c[2])) * s;
    ctx.moveTo(0, gy); ctx.lineTo(canvas.width, gy); ctx.stroke();
    polys.forEach(function (poly) {
      ctx.beginPath();
      poly.pts.forEach(function (p, i) {
        var X = canvas.width / 2 + p[0] * s, Y = canvas.height / 2 - p[1] * s;
        if (i === 0) ctx.moveTo(X, Y); else ctx.lineTo(X, Y);
      });
      ctx.closePath();
      var shade = 120 + Math.round(80 * ((poly.link * 37) % 100) / 100);
      ctx.fillStyle = "rgb(" + (shade - 70) + "," + (shade - 20) + "," + shade + ")";
      ctx.fill();
      ctx.strokeStyle = "#223344";
      ctx.stroke();
    });
    label.textContent = "t = " + data.time[k].toFixed(2) + " s";
    document.body.setAttribute("data-drawn", String(k));
  }
  var timer = null;
  play.addEventListener("click", function () {
    if (timer) { clearInterval(timer); timer = null; play.textContent = "play"; return; }
    play.textContent = "pause";
    timer = setInterval(function () {
      var k = parseInt(slider.value, 10) + 1;
      if (k >= data.time.length) k = 0;
      slider.value = String(k);
      draw();
    }, 40);
  });
  slider.addEventListener("input", draw);
  yaw.addEventListener("input", draw);
  draw();
})();
