// Accessible names and roles the theme and extensions get wrong, fixed in the
// page (tests/book/test_browser.py runs axe-core on every page and fails on any
// serious or critical violation).
//
// * A control's accessible name must contain its visible text (WCAG 2.5.3):
//   the search button shows "Search Ctrl + K" but is labelled "Search", MyST-NB's
//   folded cells show "Show code cell source" but are labelled "Toggle hidden
//   content". Without the label the name is the visible text.
// * The colour-mode button is labelled "Color mode"; the titles of its three
//   icons ("Light", "Dark", "System Settings") would count as its text, so the
//   icons lose their titles and are hidden from assistive technology.
// * docutils marks bibliography entries role="doc-biblioentry", deprecated in
//   DPUB-ARIA 1.1 and no list item; inside role="list" they must be listitems.
(function () {
  function fix() {
    document.querySelectorAll("button.search-button-field[aria-label], summary[aria-label]")
      .forEach(function (el) { if (el.textContent.trim()) el.removeAttribute("aria-label"); });
    document.querySelectorAll(".theme-switch-button svg, .theme-switch-button i").forEach(function (el) {
      el.setAttribute("aria-hidden", "true");
      el.removeAttribute("aria-labelledby");
      el.querySelectorAll("title").forEach(function (t) { t.remove(); });
    });
    document.querySelectorAll('[role="list"] > [role="doc-biblioentry"]')
      .forEach(function (el) { el.setAttribute("role", "listitem"); });
  }
  var pending = false;
  function schedule() {
    if (pending) return;
    pending = true;
    window.requestAnimationFrame(function () { pending = false; fix(); });
  }
  // Font Awesome replaces the icons with SVGs after load; fix whatever appears.
  document.addEventListener("DOMContentLoaded", function () {
    fix();
    new MutationObserver(schedule).observe(document.body, {childList: true, subtree: true});
  });
  window.addEventListener("load", fix);
})();
