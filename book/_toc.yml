# Table of contents. Chapters 1-9 are numbered, so that equations, figures and
# tables number per chapter ("(3.2)" is the second equation of chapter 3).
format: jb-book
root: intro
parts:
  - caption: Before you start
    numbered: false
    chapters:
      - file: 00_preface
  - caption: Chapters
    numbered: true
    chapters:
      - file: 01_imitation_learning
      - file: 02_policy_value
      - file: 03_max_margin_objective
      - file: 04_svm_analogy
      - file: 05_max_margin_irl
      - file: 06_structured_margins
      - file: 07_maximum_margin_planning
      - file: 08_after_max_margin
      - file: 09_conclusion
  - caption: Exercises
    numbered: false
    chapters:
      - file: exercises/01_imitation_learning
      - file: exercises/02_policy_value
      - file: exercises/03_max_margin_objective
      - file: exercises/04_svm_analogy
      - file: exercises/05_max_margin_irl
      - file: exercises/06_maximum_margin_planning
      - file: exercises/07_after_max_margin
  - caption: Back matter
    numbered: false
    chapters:
      - file: glossary
      - file: bibliography
