// The failures table: rows from the JSON beside this script, put into the page as text
// (textContent), never as markup; sorted by a clicked column, filtered, paged.
(function () {
  "use strict";
  var source = document.getElementById("failure-data");
  var body = document.querySelector("#failure-table tbody");
  if (!source || !body) {
    document.body.setAttribute("data-ready", "1");
    return;
  }
  var data = JSON.parse(source.textContent);
  var parameters = data.parameters;
  var all = data.rows;
  var PAGE = 100;
  var state = { key: 0, descending: false, page: 0, rows: all };
  var filter = document.getElementById("filter");
  var cause = document.getElementById("cause");
  // A change smaller than this (in the display unit) is not a move worth highlighting.
  var MOVED = 0.05;

  function text(tag, value) {
    var element = document.createElement(tag);
    element.textContent = value;
    return element;
  }

  function correctionCell(row) {
    var cell = document.createElement("td");
    cell.className = "correction";
    var before = row[5], after = row[6];
    var any = false;
    for (var p = 0; p < parameters.length; p++) {
      if (before[p] === null || after[p] === null) continue;
      any = true;
      var unit = parameters[p].unit;
      var words = parameters[p].name + ": " + before[p].toFixed(1) + " → " + after[p].toFixed(1) + " " + unit;
      var line = document.createElement("span");
      if (Math.abs(after[p] - before[p]) >= MOVED) {
        line.appendChild(text("mark", words));
      } else {
        line.textContent = words;
      }
      cell.appendChild(line);
    }
    if (!any) cell.textContent = "not corrected";
    return cell;
  }

  function link(url) {
    var cell = document.createElement("td");
    // Only web links: a results file could hold anything in this column.
    if (typeof url === "string" && /^https?:\/\//.test(url)) {
      var a = text("a", "open");
      a.href = url;
      a.rel = "noopener noreferrer";
      a.target = "_blank";
      cell.appendChild(a);
    }
    return cell;
  }

  function draw() {
    var rows = state.rows;
    var pages = Math.max(1, Math.ceil(rows.length / PAGE));
    state.page = Math.min(state.page, pages - 1);
    var start = state.page * PAGE;
    var fragment = document.createDocumentFragment();
    rows.slice(start, start + PAGE).forEach(function (row) {
      var tr = document.createElement("tr");
      tr.appendChild(text("td", row[0]));
      tr.appendChild(text("td", row[1]));
      tr.appendChild(text("td", row[2]));
      tr.appendChild(text("td", row[3].join(", ")));
      tr.appendChild(text("td", row[4]));
      tr.appendChild(correctionCell(row));
      tr.appendChild(text("td", row[7] === null ? "" : row[7].toFixed(2)));
      tr.appendChild(link(row[8]));
      fragment.appendChild(tr);
    });
    body.replaceChildren(fragment);
    document.getElementById("page").textContent = "page " + (state.page + 1) + " of " + pages;
    document.getElementById("shown").textContent = rows.length + " of " + all.length + " rows";
    document.getElementById("previous").disabled = state.page === 0;
    document.getElementById("next").disabled = state.page >= pages - 1;
  }

  function value(row, key) {
    var v = row[key];
    if (key === 3) return v.join(", ");
    if (key === 5) {
      // the largest move of the row
      var most = -1;
      for (var p = 0; p < parameters.length; p++) {
        if (row[5][p] !== null && row[6][p] !== null) most = Math.max(most, Math.abs(row[6][p] - row[5][p]));
      }
      return most;
    }
    return v === null ? -Infinity : v;
  }

  function select() {
    var words = filter.value.trim().toLowerCase();
    var wanted = cause.value;
    state.rows = all.filter(function (row) {
      if (wanted && row[3].indexOf(wanted) < 0) return false;
      if (!words) return true;
      return (row[0] + " " + row[1] + " " + row[2] + " " + row[3].join(" ") + " " + row[4]).toLowerCase().indexOf(words) >= 0;
    });
    sort();
  }

  function sort() {
    var key = state.key, sign = state.descending ? -1 : 1;
    state.rows = state.rows.slice().sort(function (a, b) {
      var x = value(a, key), y = value(b, key);
      return x < y ? -sign : x > y ? sign : 0;
    });
    state.page = 0;
    draw();
  }

  document.querySelectorAll("#failure-table th[data-key]").forEach(function (th) {
    th.addEventListener("click", function () {
      var key = Number(th.getAttribute("data-key"));
      state.descending = state.key === key ? !state.descending : false;
      state.key = key;
      document.querySelectorAll("#failure-table th").forEach(function (other) { other.removeAttribute("aria-sort"); });
      th.setAttribute("aria-sort", state.descending ? "descending" : "ascending");
      sort();
    });
  });
  filter.addEventListener("input", select);
  cause.addEventListener("change", select);
  document.getElementById("previous").addEventListener("click", function () { state.page -= 1; draw(); });
  document.getElementById("next").addEventListener("click", function () { state.page += 1; draw(); });
  draw();
  document.body.setAttribute("data-ready", "1");
})();
