# NeU-NBV's planner (Jin et al., IROS 2023, Sec. III-C and IV-C): the reachable candidate
# whose rendered view the network is least sure of (highest mean per-pixel uncertainty).
strategy: uncertainty
initial_views: 2          # random reachable views on the whole hemisphere
budget: 20                # images in all, the initial ones included
candidates: 50            # reachable candidates wanted per step (K)
min_angle_deg: 0.0        # view change from the current view [deg]
max_angle_deg: 60.0
max_references: 5         # nearest collected images per candidate (N)
resolution: [60, 60]      # (height, width) [px] of the uncertainty rendering
rays_per_view: 144        # rays averaged per candidate for its utility (null: every pixel)
steps: null               # LSTM steps at inference (null: the model's, 16)
prescreen_rays: 64        # coarse first pass over every candidate (null: one fine pass) ...
refine_top: 10            # ... then the 10 best re-scored with rays_per_view; the winner is among them
max_samples: 250          # cap on candidates sampled per step while too few are reachable
motion_attempts: 5        # next-ranked candidates tried when OMPL finds no path
save_uncertainty: true    # render and save the uncertainty map of each chosen view
map_resolution: [30, 30]  # (height, width) [px] of that map
