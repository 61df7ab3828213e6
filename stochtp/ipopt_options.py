"""The names of IPOPT's options, to check them before CasADi sees them.

Read from the documentation that IPOPT 3.14.19 (the one bundled with CasADi 3.8) prints with
``print_options_documentation = "yes"`` and ``print_advanced_options = "yes"``, plus ``sb``
(suppress the banner), which IPOPT registers without documenting.  The reference is IPOPT's
options page, https://coin-or.github.io/Ipopt/OPTIONS.html.  A name missing here (an option of a
newer IPOPT) is not refused outright: :func:`stochtp.solver_names.check_ipopt_names` then asks the
installed CasADi/IPOPT whether it knows it.
"""

__all__ = ["IPOPT_OPTIONS"]

#: The options of IPOPT itself, its algorithm and output (every name not of a linear solver).
_GENERAL = """
accept_after_max_steps accept_every_trial_step acceptable_compl_inf_tol acceptable_constr_viol_tol
acceptable_dual_inf_tol acceptable_iter acceptable_obj_change_tol acceptable_tol adaptive_mu_globalization
adaptive_mu_kkt_norm_type adaptive_mu_kkterror_red_fact adaptive_mu_kkterror_red_iters
adaptive_mu_monotone_init_factor alpha_for_y alpha_for_y_tol alpha_min_frac alpha_red_factor barrier_tol_factor
bound_frac bound_mult_init_method bound_mult_init_val bound_mult_reset_threshold bound_push bound_relax_factor
check_derivatives_for_naninf compl_inf_tol constr_mult_init_max constr_mult_reset_threshold constr_viol_tol
corrector_compl_avrg_red_fact corrector_type delta dependency_detection_with_rhs dependency_detector derivative_test
derivative_test_first_index derivative_test_perturbation derivative_test_print_all derivative_test_tol
diverging_iterates_tol dual_inf_tol eta_phi expect_infeasible_problem expect_infeasible_problem_ctol
expect_infeasible_problem_ytol fast_step_computation file_append file_print_level filter_margin_fact
filter_max_margin filter_reset_trigger findiff_perturbation first_hessian_perturbation fixed_mu_oracle
fixed_variable_treatment gamma_phi gamma_theta grad_f_constant gradient_approximation hessian_approximation
hessian_approximation_space hessian_constant honor_original_bounds hsllib inf_pr_output jac_c_constant
jac_d_constant jacobian_approximation jacobian_regularization_exponent jacobian_regularization_value kappa_d
kappa_sigma kappa_soc least_square_init_duals least_square_init_primal limited_memory_aug_solver
limited_memory_init_val limited_memory_init_val_max limited_memory_init_val_min limited_memory_initialization
limited_memory_max_history limited_memory_max_skipping limited_memory_update_type line_search_method
linear_scaling_on_demand linear_solver linear_system_scaling max_cpu_time max_filter_resets max_hessian_perturbation
max_iter max_refinement_steps max_resto_iter max_soc max_soft_resto_iters max_wall_time mehrotra_algorithm
min_hessian_perturbation min_refinement_steps mu_init mu_linear_decrease_factor mu_max mu_max_fact mu_min mu_oracle
mu_strategy mu_superlinear_decrease_power mu_target neg_curv_test_reg neg_curv_test_tol nlp_lower_bound_inf
nlp_scaling_constr_target_gradient nlp_scaling_max_gradient nlp_scaling_method nlp_scaling_min_value
nlp_scaling_obj_target_gradient nlp_upper_bound_inf nu_inc nu_init num_linear_variables obj_max_inc
obj_scaling_factor option_file_name output_file pardisolib perturb_always_cd perturb_dec_fact perturb_inc_fact
perturb_inc_fact_first point_perturbation_radius print_advanced_options print_frequency_iter print_frequency_time
print_info_string print_level print_options_documentation print_options_mode print_timing_statistics
print_user_options quality_function_centrality quality_function_max_section_steps quality_function_norm_type
quality_function_section_qf_tol quality_function_section_sigma_tol recalc_y recalc_y_feas_tol replace_bounds
required_infeasibility_reduction residual_improvement_factor residual_ratio_max residual_ratio_singular
resto_failure_feasibility_threshold resto_penalty_parameter resto_proximity_weight rho s_max s_phi s_theta sb
sigma_max sigma_min skip_corr_if_neg_curv skip_corr_in_monotone_mode skip_finalize_solution_call slack_bound_frac
slack_bound_push slack_move soc_method soft_resto_pderror_reduction_factor start_with_resto tau_min theta_max_fact
theta_min_fact timing_statistics tiny_step_tol tiny_step_y_tol tol warm_start_bound_frac warm_start_bound_push
warm_start_entire_iterate warm_start_init_point warm_start_mult_bound_push warm_start_mult_init_max
warm_start_same_structure warm_start_slack_bound_frac warm_start_slack_bound_push warm_start_target_mu
watchdog_shortened_iter_trigger watchdog_trial_iter_max
"""

#: The options of each linear solver IPOPT can call, without the solver's prefix (``ma27_pivtol``: ``pivtol``).
_LINEAR_SOLVERS = {
    "ma27": ("ignore_singularity la_init_factor liw_init_factor meminc_factor pivtol pivtolmax print_level "
             "skip_inertia_check"),
    "ma57": ("automatic_scaling block_size node_amalgamation pivot_order pivtol pivtolmax pre_alloc print_level "
             "small_pivot_flag"),
    "ma77": "buffer_lpage buffer_npage file_size maxstore nemin order print_level small static u umax",
    "ma86": "nemin order print_level scaling small static u umax",
    "ma97": ("nemin order print_level scaling scaling1 scaling2 scaling3 small solve_blas3 switch1 switch2 switch3 u "
             "umax"),
    "mumps": "dep_tol mem_percent permuting_scaling pivot_order pivtol pivtolmax print_level scaling",
    "pardiso": ("iter_coarse_size iter_dropping_factor iter_dropping_schur iter_inverse_norm_factor iter_max_levels "
                "iter_max_row_fill iter_relative_tol iterative matching_strategy max_droptol_corrections max_iter "
                "max_iterative_refinement_steps msglvl order skip_inertia_check"),
    "spral": ("cpu_block_size gpu_perf_coeff ignore_numa max_load_inbalance min_gpu_work nemin order pivot_method "
              "print_level scaling scaling_1 scaling_2 scaling_3 small small_subtree_threshold switch_1 switch_2 "
              "switch_3 u umax use_gpu"),
}

#: Every option name of IPOPT 3.14 (283 names).
IPOPT_OPTIONS = frozenset(_GENERAL.split()) | frozenset(
    f"{solver}_{name}" for solver, names in _LINEAR_SOLVERS.items() for name in names.split())
